#!/usr/bin/env bash
# Install the Debian packages needed for headless MuJoCo rendering, and the
# headless browser that checks the results pages (`dexterity report`).
#
# Idempotent: a package is installed only if `dpkg -s` says it is missing,
# and `apt-get update` runs only when something has to be installed.
#
# Backend: EGL with Mesa's llvmpipe software rasteriser (no GPU, no display).
# Use it with:   export MUJOCO_GL=egl     (must be set BEFORE `import mujoco`)
# PyOpenGL (a dependency of the mujoco wheel) then picks PYOPENGL_PLATFORM=egl
# by itself; leave PYOPENGL_PLATFORM unset or set it to "egl".
#
# Environment knobs:
#   MUJOCO_GL=osmesa   install OSMesa (libosmesa6) instead of EGL.
#   WITH_FFMPEG=auto   (default) install Debian's ffmpeg only if the Python
#                      below has imageio-ffmpeg but its bundled binary is
#                      unusable and there is no ffmpeg on PATH.
#   WITH_FFMPEG=yes|no force / skip Debian's ffmpeg.
#   WITH_BROWSER=yes   (default) install Debian's chromium and chromium-driver,
#                      which the slow test of the results page runs headless;
#   WITH_BROWSER=no    skip them (that test is then skipped).
#   PYTHON=path        interpreter used for the checks (default: .venv/bin/python
#                      of the repo if present, else python3).
#
# Options:
#   --check            after installing, render a 64x64 frame with mujoco and
#                      fail if it is blank (needs mujoco in $PYTHON).
set -euo pipefail

repo_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
backend="${MUJOCO_GL:-egl}"
with_ffmpeg="${WITH_FFMPEG:-auto}"
with_browser="${WITH_BROWSER:-yes}"
check=0
for arg in "$@"; do
  case "$arg" in
    --check) check=1 ;;
    -h|--help) sed -n '2,27p' "${BASH_SOURCE[0]}"; exit 0 ;;
    *) echo "unknown argument: $arg" >&2; exit 2 ;;
  esac
done

if [[ -n "${PYTHON:-}" ]]; then
  python="$PYTHON"
elif [[ -x "$repo_root/.venv/bin/python" ]]; then
  python="$repo_root/.venv/bin/python"
else
  python="$(command -v python3 || true)"
fi

case "$backend" in
  egl)
    # libEGL.so.1 (glvnd), Mesa's EGL vendor lib, swrast/llvmpipe DRI driver,
    # and libOpenGL.so.0 which PyOpenGL's EGL platform loads for GL calls.
    packages=(libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0)
    ;;
  osmesa)
    packages=(libosmesa6)
    ;;
  *)
    echo "unsupported MUJOCO_GL=$backend (use egl or osmesa)" >&2
    exit 2
    ;;
esac

need_ffmpeg=0
case "$with_ffmpeg" in
  yes) need_ffmpeg=1 ;;
  no) ;;
  auto)
    if [[ -n "$python" ]] && "$python" -c 'import imageio_ffmpeg' 2>/dev/null; then
      if ! "$python" -c 'import imageio_ffmpeg, subprocess; subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-version"], check=True, capture_output=True)' 2>/dev/null \
         && ! command -v ffmpeg >/dev/null 2>&1; then
        need_ffmpeg=1
      fi
    else
      echo "note: imageio-ffmpeg not importable from '${python:-python3}';" \
           "video needs it (pip install imageio imageio-ffmpeg) - not installing Debian ffmpeg" >&2
    fi
    ;;
  *) echo "WITH_FFMPEG must be auto, yes or no" >&2; exit 2 ;;
esac
if (( need_ffmpeg )); then
  packages+=(ffmpeg)
fi
case "$with_browser" in
  yes) packages+=(chromium chromium-driver) ;;
  no) ;;
  *) echo "WITH_BROWSER must be yes or no" >&2; exit 2 ;;
esac

missing=()
for pkg in "${packages[@]}"; do
  if ! dpkg -s "$pkg" 2>/dev/null | grep -q '^Status: install ok installed'; then
    missing+=("$pkg")
  fi
done

if (( ${#missing[@]} )); then
  if [[ "$(id -u)" -eq 0 ]]; then
    sudo=()
  elif command -v sudo >/dev/null 2>&1; then
    sudo=(sudo)
  else
    echo "need root (or sudo) to install: ${missing[*]}" >&2
    exit 1
  fi
  echo "installing: ${missing[*]}"
  "${sudo[@]}" apt-get update -qq
  "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive \
    apt-get install -y -qq --no-install-recommends "${missing[@]}"
else
  echo "system packages already present: ${packages[*]}"
fi

if (( check )); then
  if [[ -z "$python" ]]; then
    echo "--check: no python found" >&2
    exit 1
  fi
  MUJOCO_GL="$backend" "$python" - <<'EOF'
import mujoco
xml = """<mujoco><worldbody><light pos="0 0 3" dir="0 0 -1"/>
<geom type="plane" size="1 1 .1" rgba=".2 .3 .4 1"/>
<geom type="box" pos="0 0 .2" size=".2 .2 .2" rgba=".8 .2 .1 1"/>
</worldbody></mujoco>"""
m = mujoco.MjModel.from_xml_string(xml)
d = mujoco.MjData(m)
mujoco.mj_forward(m, d)
with mujoco.Renderer(m, 64, 64) as r:
    r.update_scene(d)
    img = r.render()
assert img.shape == (64, 64, 3) and img.std() > 1.0, "rendered image is blank"
import os
print(f"render check ok (MUJOCO_GL={os.environ.get('MUJOCO_GL')}, std={img.std():.1f})")
EOF
fi
