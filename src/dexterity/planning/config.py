"""Planner configuration: validated dataclasses and the presets named after the paper's settings."""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field

import numpy as np

from dexterity.coupling import check_beta
from dexterity.planning.sampling import INTERPOLATIONS
from dexterity.validation import kind_problems

SCHEDULES = ("linear", "constant")
SHIFT_FILLS = ("fresh", "hold")
ACTION_RATE_DIMS = ("all", "bases")
METHODS = ("topdm", "mppi")
EXPERIENCE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
"""An experience set's name (``PlannerConfig.experience``): it is part of run file names."""


@dataclass(frozen=True)
class PlannerConfig:
    """Every knob of TOPDM and MPPI (Charlesworth & Montana 2021, Algorithm 1 and Appendix A)."""

    method: str = "topdm"
    """"topdm" (elites duplicated, sparse noise) or "mppi" (exponentially weighted mean)."""
    horizon: int = 20
    """tau: environment steps planned ahead."""
    iterations: int = 20
    """N_i: optimisation iterations per control step (the schedule's mean)."""
    population: int = 1000
    """N_t: action sequences rolled out per iteration."""
    elite_frac: float = 0.05
    """f_b: fraction of each population kept as elites (TOPDM)."""
    beta: float = 0.7
    """Action coupling: a_s = beta mu_s + (1 - beta) a_{s-1}; 1.0 turns it off."""
    sigma_init: float = 0.9
    """sigma_i: scale of the fresh Gaussian means."""
    sigma_noise: float = 0.3
    """sigma_n: scale of the perturbation noise."""
    noise_frac: float = 0.3
    """f_n: probability that an entry is perturbed (1.0 = dense noise, modification 3 off)."""
    carry_over: bool = True
    """Modification 2: warm-start rows from the previous plan's best sequence, shifted by one."""
    carry_frac: float = 1.0
    """Fraction of rows warm-started when carry_over is on (init_frac_prev_best)."""
    forget_frac: float = 0.0
    """Probability that a row's previous action is zeroed (it then starts uncoupled)."""
    success_bonus: bool = True
    """Add sum_j success_j s_{tau-1-j} to the score (public code)."""
    tau_scaler: float = 1.0
    """s_j = tau_scaler^(j+1) weights step j of the score."""
    schedule: str = "linear"
    """"linear": about 2.5 N_i at t=0 falling to N_i/2 at T/2 (public code); "constant": N_i."""
    kappa: float = 1.0
    """MPPI temperature of the weights exp(kappa R)."""
    mask_after_termination: bool = False
    """Ignore rewards after a rollout terminates (Humanoid)."""
    # ---- sample-efficiency options of post-2021 sampling MPC (TOPDM only; all off by default)
    noise_exponent: float = 0.0
    """Power-law exponent of the noise along the horizon (iCEM): 0 white (the paper), 2-3.5 smooth.
    With an exponent, sparse noise (f_n < 1) picks whole action dimensions, not single entries."""
    knots: int = 0
    """Decision variables per action dimension along the horizon (MuJoCo MPC splines); 0 = one per step."""
    interpolation: str = "linear"
    """How actions between knots are made: "zero" (hold), "linear", "cubic" (Hermite)."""
    shift_fill: str = "fresh"
    """What a warm-started sequence holds at the step its shift brings in past the old horizon:
    "fresh", a new draw of scale sigma_i (the paper), or "hold", its own last action repeated (a
    spline held past its last knot). A fresh draw is a random action that reaches the front of the
    plan ``horizon`` plans later, refined only by their sparse perturbations and selection: with the
    authors' 20,000-40,000 rollouts a step that selection is thorough, with a few hundred it is not,
    and the hands are driven by barely selected draws. Holding makes the present action the default
    future and leaves every change to the perturbations."""
    population_decay: float = 1.0
    """iCEM's gamma: iteration i rolls out N_t / gamma^i sequences (at least two per elite)."""
    keep_elites: int = 0
    """Elites of the last plan, shifted by one step, that seed the next plan's carried population
    (iCEM's shift-elites; with few iterations per step the search continues across steps)."""
    elite_mean: bool = False
    """Each refilled population rolls out its elites' mean in place of one perturbed copy (CEM's
    fitted mean; iCEM adds it to its samples). TOPDM only ever executes a sequence it sampled, so
    near the goal it moves by whole perturbations of sigma_n on a few dimensions; the mean of the
    elites takes the average of the perturbations that helped, a step about sigma_n / sqrt(elites)
    long in every dimension at once, which a held object's last centimetre may need."""
    noise_decay: float = 1.0
    """sigma_n is multiplied by this after every iteration of a plan (annealing, DIAL-MPC)."""
    elite_noise_floor: float = 0.0
    """0: sigma_n is fixed (the paper). Above 0, a plan's perturbations follow its elites' spread,
    per knot and action dimension, as CEM's fitted standard deviation does, between this fraction
    of sigma_n and sigma_n: where the elites agree the search turns fine (the precise pose after
    the object arrives), where they disagree it stays wide."""
    horizon_noise_growth: float = 0.0
    """sigma_n grows linearly along the horizon to (1 + this) times at its end (DIAL-MPC)."""
    explore_frac: float = 0.0
    """Fraction of perturbed sequences drawn wide (sigma_i, dense) instead of narrow (MuJoCo MPC)."""
    noise_scale_range: float = 1.0
    """Above 1, each perturbed sequence's sigma_n is multiplied by its own factor, drawn log-uniformly
    from [1/r, r]: one population searches at many scales at once. Halving sigma_n (0.15) dropped
    every caught egg of its screen, where a wider step escapes a falling hold; a finer step places
    and turns the object in the last centimetre. A spread of scales offers both in every plan
    instead of choosing one (a continuous form of the mixture of narrow and wide samples)."""
    tail_frac: float = 0.0
    """Fraction of each refilled population's perturbed sequences that keep their parent elite's
    actions up to a random step (uniform over the horizon's steps after the first) and are perturbed
    only after it; every refilled sequence that shares its parent's first steps is then rolled out
    from the state the parent's rollout reached there, and an unperturbed elite copy is not rolled
    out again at all (the score of a deterministic rollout is known). A tail-only sequence costs a
    random fraction of the horizon, so a budget buys more sequences: the search per simulated step
    grows, while the executed action is still chosen among whole sequences. One knot per step only,
    and no lookahead (the parents' states are recorded over the horizon)."""
    elites_per_first_step: int = 0
    """Above 0, at most this many of a population's elites may share a first step: the elites are the
    best rows in rank order, passing over a row whose first step that many elites already hold. With
    ``tail_frac`` the tail-only rows, which keep their parent's first step and change less of its
    rollout, win the selection: a plan's kept elites end holding 1-3 different first steps where
    the reference's hold all 5, so the step that is executed is searched by the first iterations
    only, however much the later steps improve. 0: the elites are the best rows."""
    lookahead: int = 0
    """Steps past the horizon over which each iteration's most promising rows (twice the elites,
    by their score over the horizon) are rolled out again; the elites, the best sequence and the
    executed action are then chosen by the longer score. A catch whose egg rolls out of the palm
    just after the horizon, which a 10-step plan cannot see, is then passed over, for the price of
    a few long rollouts instead of a population of them."""
    shrink_horizon: bool = False
    """Plans near the episode's end roll out only the steps left in it (shrinking-horizon MPC):
    the paper's planner keeps optimising, and paying for, steps after the time limit that no
    return counts, which is a fifth of a 20-step horizon's rollouts over a 50-step episode."""
    log_reward_weight: float = 0.0
    """Adds this times the sum of log rewards to a rollout's score. A pose reward
    ``exp(-k (m d_pos + d_rot))`` is about 0 wherever the object is far from its goal, so the
    paper's score cannot tell a throw that lands the object turned from one that lands it at the
    wrong angle until it has landed; its log, ``-k (m d_pos + d_rot)``, is the weighted distance
    itself (a residual cost, as MuJoCo MPC's), which ranks the far rollouts by how close and how
    well turned they bring the object. Near the goal the reward's own term still decides when the
    weight is small. Needs the dense pose rewards (not sparse or pen-spin); a dropped object's reward of 0
    counts as the log of the smallest float (``planner.DROPPED_REWARD``)."""
    residual_weight: float = 0.0
    """Subtracts this times the sum over the horizon of the task's residual, ``sum_objects d_pos /
    pos_tolerance + d_rot / rot_tolerance`` (:meth:`PoseReward.residual`), from a rollout's score: the
    success test's own distances, each in units of its tolerance. Like the log reward it ranks the
    rollouts far from the goal by how far and how turned they leave the object, but it weighs 1 cm as
    much as 0.1 rad, as the success test does, where the catches' reward ``exp(-0.2 (50 d_pos +
    d_rot))`` weighs 1 cm as much as 0.5 rad (the hand-overs' as 0.2), so a plan that holds a caught
    egg in place but turned 1.5 rad scores nearly as well as one that turns it. Needs goal poses."""
    residual_until_within: float = 0.0
    """Metres. Above 0, the residual counts only in plans made while some object is at least this far
    from its goal position (the transfer: passed or thrown, not yet in the goal's hand); once every
    object is within it, plans score as with ``residual_weight`` 0. The authors' eggs arrive in the
    second hand turned a median 0.17 rad and ours 0.58, and a residual over the whole episode turned the thrown
    egg and the pen more before they arrived but then dropped the caught egg: this asks for the
    turn while the object is passed and leaves holding it to the reward. Stateless: each plan reads
    its own start, so a dropped object brings the residual back."""
    transfer_horizon: int = 0
    """Above 0, the plans of the transfer, as ``residual_until_within`` marks it (some object at least
    that far from its goal position), look this many steps ahead instead of ``horizon``; once every
    object is within it, plans look ``horizon`` ahead again. A 20-step plan sees a whole pass or
    throw where a 10-step one sees half of it, and the authors' 20-step plans pass the egg by step
    20 where the residual's 10-step plans pass it at 22 (quartiles 18-35) or never. Shorter than
    ``horizon`` it does the converse: a quick 10-step transfer, and the long plans kept for the
    turn in the hand, which only 20-step plans have done here. Warm starts are cut or padded with
    fresh steps when the phase changes. One knot per step only (``knots`` 0). The nominal budget
    counts ``horizon``: the transfer's rollouts, longer or shorter, are recorded as simulated."""
    log_reward_from_within: float = 0.0
    """Metres. Above 0, the log reward counts only in plans made once every object is within this of
    its goal position (in the goal's hand); the plans of the transfer score by the reward alone. The
    converse of ``residual_until_within``: a 20-step plan scored by the reward alone passes the egg
    turned as the authors' planner does (a median 0.15 rad at arrival), but with a dense term during
    the transfer it keeps the egg in the first hand; once the object has arrived, the log reward's
    10-step plans hold it within 1 cm for more steps than the reward's 20-step ones, which end the
    thrown egg 1.4-5.5 cm from its goal on 8 of 10 seeds at 2 M. Stateless, like the residual's gate:
    a dropped object takes the plans back to the reward alone."""
    final_success_weight: float = 0.0
    """Adds this times a rollout's success at the episode's last step, once the plan's horizon reaches
    it, to the rollout's score. An episode is solved by its last step alone, but the paper's score
    weighs every step of the horizon alike, so a plan near the end that keeps the object in the goal
    until the step before the last outscores one that succeeds at the last: three of the 16 episodes
    `icem+horizon=20` leaves unsolved at 2 M were in the goal for 11-17 steps and out of it only at
    the last 1-3."""
    action_rate_weight: float = 0.0
    """Subtracts this times the sum over the horizon of each step's squared action change,
    ``||a_s - a_{s-1}||^2`` over the action dimensions (from the action executed before the plan at
    its first step), from a rollout's score: MuJoCo MPC's control-smoothness cost. The paper's score
    has none, and its executed actions change by 0.3-0.4 per dimension every step (squared and
    summed, a median 9-12 a step on the two-hand tasks), since each plan's best differs from the
    last's. After a catch that jitter moves the egg: while it is near its goal the catching palm's
    height changes 1.02 cm a step, the egg's 1.08 cm, and the two changes are correlated (0.68;
    medians over `icem+horizon=20`'s ten seeds at 2 M), so an egg in the goal's 1 cm rarely stays
    there. A weight of 0.01 prices a switch of 10 at a tenth of a step's reward."""
    action_rate_dims: str = "all"
    """Which action dimensions ``action_rate_weight`` counts: "all", or "bases", the commands of the
    moving hands' bases (none on the fixed-hand tasks, where the cost is then 0 and plans are the
    same as without it). Over all dimensions the cost smoothed the fingers, which the pens' turns
    need, and left the catching palm rising and falling 1.3 cm a step as before (session 26's
    screen); the palm is moved by its base, so "bases" prices only what moves it."""
    replan_every: int = 1
    """Plan at every this-many control steps and execute the plan's first that many actions, the
    ones after the first open loop. The rollouts are the environment itself, so those actions reach
    exactly the states the plan's rollout predicted: a plan every k steps is k times fewer plans,
    and a budget buys each k times the rollouts. The price is that the later actions are chosen by
    one plan, with fewer steps ahead of them, and are not planned again each with its own step
    first. The next plan starts from the last one's sequences moved k steps on. Near the episode's
    end a plan executes at most the steps it rolled out."""
    patience: int = 0
    """Stop a plan's iterations after this many without improving the best score; 0 never stops."""
    stop_when_held: bool = False
    """Stop a plan's iterations once its best rollout succeeds at every step of the horizon."""
    budget_bank: bool = False
    """Iterations saved by stopping early are banked; a plan still improving at the end of its
    schedule spends up to as many again from the bank (needs patience to know it is improving)."""
    persist_below: float = 0.0
    """Above 0, a plan whose best score is more than this below the last plan's is falling: patience
    does not stop it, and with ``budget_bank`` it draws on the bank at the end of its schedule (up to
    ``persist_draw`` times its iterations again) whether or not it is still improving. A plan's best
    score falls when it foresees the object leaving the goal (the caught eggs that the log reward
    drops at 0.5 M fall by 1.0-2.0 a step for five steps or more before the egg is gone), and those
    are the plans that patience stops soonest: three iterations without a better score end all but
    one of them at 4 iterations where the schedule allows 5-12, while one plan from such a state with
    four times the iterations finds a better hold (``search_probe.py``). 1.0 is one step's success
    bonus: the plan expects one step fewer in the goal than the last did. A plan that does not fall
    plans as without it."""
    persist_draw: int = 1
    """How many times its schedule's iterations a falling plan (``persist_below``) may draw from the
    bank, where a plan still improving draws at most once its schedule. Doubling a late plan's 4
    iterations changed little (session 32's screen), while one plan from a dropping catch's state
    scored 20.08 with four times the iterations against 15.63 (``search_probe.py``, session 25), and
    the catch episodes hold 29-89 banked iterations at their first fall."""
    experience: str = ""
    """The experience set (:mod:`dexterity.planning.experience`) whose solved episodes ``experience_rows``
    draws on: a name, read from ``results/experience/{name}/{env_id}.npz`` by the runner."""
    experience_rows: int = 0
    """Rows of each plan's first population replaced by the actions the ``experience`` set's episodes
    executed from the states nearest this one (one per episode; the nearest first, from the row
    ``population - experience_rows`` on), after every random number is drawn: the rest of the
    population is as without them, and no rollout is added. The caught eggs the log reward drops at
    0.5 M and the pens it leaves turned are states the planner has solved on other seeds; 0 draws on
    none."""
    name: str = field(default="custom", compare=False)

    def __post_init__(self) -> None:
        wrong_kinds = kind_problems(self)
        if wrong_kinds:  # the range checks below would meet them as TypeErrors, or pass NaN
            raise ValueError("invalid planner configuration: " + "; ".join(wrong_kinds))
        problems = []
        if self.method not in METHODS:
            problems.append(f"method must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.schedule not in SCHEDULES:
            problems.append(f"schedule must be one of {', '.join(SCHEDULES)}, got {self.schedule!r}")
        for name in ("horizon", "iterations", "population"):
            if getattr(self, name) < 1:
                problems.append(f"{name} must be at least 1, got {getattr(self, name)}")
        for name in ("elite_frac", "noise_frac", "carry_frac", "forget_frac"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                problems.append(f"{name} must lie in [0, 1], got {value}")
        try:
            check_beta(self.beta)
        except ValueError as error:
            problems.append(str(error))
        for name in ("sigma_init", "sigma_noise", "tau_scaler", "kappa"):
            if getattr(self, name) <= 0:
                problems.append(f"{name} must be positive, got {getattr(self, name)}")
        problems += self._sample_efficiency_problems()
        if self.method == "topdm" and not problems:
            if self.carry_over:
                populations = [
                    round(self.carry_frac * self.population),
                    self.population - round(self.carry_frac * self.population),
                ]
            else:
                populations = [self.population]
            for size in filter(None, populations):
                elites = round(self.elite_frac * size)
                if elites < 1:
                    problems.append(f"elite_frac {self.elite_frac} of a population of {size} keeps no elite")
                elif size % elites:
                    problems.append(
                        f"the elite count {elites} (elite_frac {self.elite_frac} of {size}) does not divide the"
                        f" population {size}: elites cannot be duplicated uniformly"
                    )
        if problems:
            raise ValueError("invalid planner configuration: " + "; ".join(problems))

    def _sample_efficiency_problems(self) -> list[str]:
        problems = []
        shortest = min(self.horizon, self.transfer_horizon or self.horizon)  # of a plan's two horizons
        if self.interpolation not in INTERPOLATIONS:
            problems.append(f"interpolation must be one of {', '.join(INTERPOLATIONS)}, got {self.interpolation!r}")
        if self.action_rate_dims not in ACTION_RATE_DIMS:
            problems.append(
                f"action_rate_dims must be one of {', '.join(ACTION_RATE_DIMS)}, got {self.action_rate_dims!r}"
            )
        elif self.action_rate_dims != "all" and not self.action_rate_weight:
            problems.append("action_rate_dims chooses what action_rate_weight counts: it needs action_rate_weight > 0")
        if self.shift_fill not in SHIFT_FILLS:
            problems.append(f"shift_fill must be one of {', '.join(SHIFT_FILLS)}, got {self.shift_fill!r}")
        if self.knots < 0 or self.knots > self.horizon:
            problems.append(f"knots must lie in [0, horizon {self.horizon}] (0 = one per step), got {self.knots}")
        minimum_knots = {"zero": 1, "linear": 2, "cubic": 3}.get(self.interpolation, 1)
        if 0 < self.knots < minimum_knots:
            problems.append(f"{self.interpolation} interpolation needs {minimum_knots} knots or more, got {self.knots}")
        if not 0.0 <= self.noise_exponent <= 5.0:
            problems.append(f"noise_exponent must lie in [0, 5], got {self.noise_exponent}")
        if self.population_decay < 1.0:
            problems.append(f"population_decay must be at least 1 (populations shrink), got {self.population_decay}")
        if not 0.0 < self.noise_decay <= 1.0:
            problems.append(f"noise_decay must lie in (0, 1], got {self.noise_decay}")
        if not 0.0 <= self.elite_noise_floor <= 1.0:
            problems.append(f"elite_noise_floor must lie in [0, 1] (of sigma_n), got {self.elite_noise_floor}")
        if self.horizon_noise_growth < 0:
            problems.append(f"horizon_noise_growth must be non-negative, got {self.horizon_noise_growth}")
        if not 0.0 <= self.explore_frac <= 1.0:
            problems.append(f"explore_frac must lie in [0, 1], got {self.explore_frac}")
        if self.noise_scale_range < 1.0:
            problems.append(f"noise_scale_range must be at least 1 (scales in [1/r, r]), got {self.noise_scale_range}")
        if not 0.0 <= self.tail_frac <= 1.0:
            problems.append(f"tail_frac must lie in [0, 1], got {self.tail_frac}")
        elif self.tail_frac and (self.knots or self.lookahead):
            problems.append("tail_frac needs one knot per step (knots 0) and no lookahead")
        elif self.tail_frac and shortest < 2:
            problems.append("tail_frac perturbs a sequence after its first step: it needs a horizon of 2 or more")
        for name in (
            "log_reward_weight",
            "residual_weight",
            "residual_until_within",
            "log_reward_from_within",
            "final_success_weight",
            "action_rate_weight",
            "persist_below",
        ):
            if getattr(self, name) < 0:
                problems.append(f"{name} must be non-negative, got {getattr(self, name)}")
        if self.residual_until_within and not self.residual_weight:
            problems.append("residual_until_within limits the residual to the transfer: it needs residual_weight > 0")
        if self.log_reward_from_within and not self.log_reward_weight:
            problems.append(
                "log_reward_from_within limits the log reward to the goal's hand: it needs log_reward_weight > 0"
            )
        if self.transfer_horizon < 0:
            problems.append(f"transfer_horizon must be non-negative, got {self.transfer_horizon}")
        elif self.transfer_horizon and not self.residual_until_within:
            problems.append("transfer_horizon plans the transfer that residual_until_within marks: it needs it above 0")
        elif self.transfer_horizon and self.knots:
            problems.append("transfer_horizon needs one knot per step (knots 0): knots are fixed to one horizon")
        if self.replan_every < 1:
            problems.append(f"replan_every must be at least 1 (a plan every step), got {self.replan_every}")
        elif self.replan_every > shortest:
            problems.append(
                f"replan_every {self.replan_every} executes more actions than a plan of horizon {shortest} holds"
            )
        if self.patience < 0 or self.keep_elites < 0 or self.lookahead < 0:
            problems.append("patience, keep_elites and lookahead must be non-negative")
        if self.elites_per_first_step < 0:
            problems.append(f"elites_per_first_step must be non-negative (0: no cap), got {self.elites_per_first_step}")
        if self.budget_bank and self.patience == 0:
            problems.append("budget_bank needs patience > 0: without it no plan stops early to save iterations")
        if self.persist_below and self.patience == 0:
            problems.append("persist_below keeps falling plans from stopping early: it needs patience > 0")
        if self.persist_draw < 1:
            problems.append(f"persist_draw must be at least 1 (once the schedule), got {self.persist_draw}")
        elif self.persist_draw > 1 and not (self.persist_below and self.budget_bank):
            problems.append(
                "persist_draw sizes a falling plan's draw on the bank: it needs persist_below > 0 and budget_bank"
            )
        if self.experience_rows < 0:
            problems.append(f"experience_rows must be non-negative, got {self.experience_rows}")
        elif bool(self.experience_rows) != bool(self.experience):
            problems.append("experience_rows draws on the experience set: set both, or neither")
        elif self.experience_rows and self.knots:
            problems.append("experience_rows proposes executed actions, one per step: it needs knots 0")
        elif self.experience_rows >= self.population:
            problems.append(
                f"experience_rows {self.experience_rows} leaves none of the population of {self.population} to search"
            )
        if self.experience and not EXPERIENCE_NAME.fullmatch(self.experience):
            problems.append(
                f"experience is a name of letters, digits, '.', '_' and '-' (it is part of run names), got"
                f" {self.experience!r}"
            )
        if self.method == "mppi" and self.uses_sample_efficiency_options:
            problems.append("the sample-efficiency options apply to TOPDM only; MPPI stays the paper's baseline")
        if self.keep_elites and not self.carry_over:
            problems.append("keep_elites seeds the carried population: it needs carry_over")
        elif self.keep_elites > max(round(self.elite_frac * round(self.carry_frac * self.population)), 1):
            problems.append(f"keep_elites {self.keep_elites} exceeds the elites of the carried population")
        return problems

    @property
    def uses_sample_efficiency_options(self) -> bool:
        """Whether any option beyond the paper's is switched on (the planner then takes its general path)."""
        defaults = {f.name: f.default for f in dataclasses.fields(self)}
        return any(getattr(self, name) != defaults[name] for name in SAMPLE_EFFICIENCY if name != "interpolation")

    def record(self) -> dict:
        """The settings a demonstration stores: every field, except the sample-efficiency options
        left at their defaults, so files of the paper's presets read as they always have."""
        defaults = {f.name: f.default for f in dataclasses.fields(self)}
        return {
            name: value
            for name, value in dataclasses.asdict(self).items()
            if name not in SAMPLE_EFFICIENCY or value != defaults[name] or self.knots and name == "interpolation"
        }

    def with_overrides(self, **overrides: object) -> PlannerConfig:
        """A copy with some fields changed; a misspelt field name is an error, not ignored."""
        known = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"unknown planner setting(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        return dataclasses.replace(self, **overrides)

    def check_episode(self, episode_steps: int) -> None:
        for name in ("horizon", "transfer_horizon"):
            if getattr(self, name) + self.lookahead > episode_steps:
                looked = f" and lookahead {self.lookahead}" if self.lookahead else ""
                raise ValueError(
                    f"{name} {getattr(self, name)}{looked} is longer than the episode ({episode_steps} steps)"
                )

    def looked_ahead(self, rows: int, elites: int) -> int:
        """Rows of a population of ``rows`` with ``elites`` elites rolled out again past the horizon."""
        return min(2 * elites, rows) if self.lookahead else 0

    def population_at(self, initial: int, iteration: int) -> int:
        """Rows a population that started with ``initial`` rolls out at ``iteration`` (iCEM's decay),
        never fewer than two per elite."""
        if self.population_decay == 1.0:
            return initial
        return max(round(initial / self.population_decay**iteration), 2 * round(self.elite_frac * initial))

    def nominal_sim_steps(self, episode_steps: int) -> int:
        """Environment steps an episode simulates when no plan stops early: sum_t N_i(t) N_t tau
        (with ``tail_frac``, the expected steps when every perturbation changes a sequence's first
        step it may change)."""
        carried = round(self.carry_frac * self.population) if self.carry_over else 0
        total = 0.0
        for t in self.planned_steps(episode_steps):
            steps, long = self.rollout_steps(t, episode_steps)
            parts = [self.population] if t == 0 or not carried else [carried, self.population - carried]
            for i in range(self.iterations_at(t, episode_steps)):
                for p in filter(None, parts):
                    rows = self.population_at(p, i)
                    again = self.looked_ahead(rows, round(self.elite_frac * p)) if long > steps else 0
                    if i and self.tail_frac:
                        total += self._tail_refill_steps(rows, p, steps)
                    else:
                        total += rows * steps + again * long
        return round(total)

    def _tail_refill_steps(self, rows: int, initial: int, steps: int) -> float:
        """Expected steps a refilled population of ``rows`` (of one that started with ``initial``) rolls
        out with ``tail_frac``: nothing for the elites' copies, all ``steps`` for a whole perturbed
        sequence, and for a tail-only one those from its random first perturbed step (1 to horizon - 1)."""
        perturbed = rows - round(self.elite_frac * initial)
        tail = float(np.mean([steps - min(first, steps) for first in range(1, self.horizon)]))
        return perturbed * ((1 - self.tail_frac) * steps + self.tail_frac * tail)

    def planned_steps(self, episode_steps: int) -> list[int]:
        """The control steps at which a plan is made (every step unless ``replan_every``); each
        executes ``replan_every`` actions, or the fewer it rolled out near the episode's end."""
        steps, t = [], 0
        while t < episode_steps:
            steps.append(t)
            t += min(self.replan_every, self.rollout_steps(t, episode_steps)[0])
        return steps

    def rollout_steps(self, t: int, episode_steps: int) -> tuple[int, int]:
        """Steps rolled out at control step ``t``: over the horizon, and with the lookahead."""
        steps, long = self.horizon, self.horizon + self.lookahead
        if self.shrink_horizon:
            left = episode_steps - t
            steps, long = min(steps, left), min(long, left)
        return steps, long

    def iterations_at(self, t: int, episode_steps: int) -> int:
        """N_i(t): the public code's linear schedule, or the constant N_i."""
        if self.schedule == "constant":
            return self.iterations
        half = max(episode_steps // 2, 1)
        min_it = self.iterations // 2
        y0 = int(2 * (self.iterations * episode_steps - min_it * episode_steps) / half)
        return max(int(max(min_it + y0 - (y0 / half) * t, 1)), min_it, 1)


SAMPLE_EFFICIENCY = (
    "noise_exponent",
    "knots",
    "interpolation",
    "shift_fill",
    "population_decay",
    "keep_elites",
    "elite_mean",
    "noise_decay",
    "elite_noise_floor",
    "horizon_noise_growth",
    "explore_frac",
    "noise_scale_range",
    "tail_frac",
    "elites_per_first_step",
    "replan_every",
    "lookahead",
    "shrink_horizon",
    "log_reward_weight",
    "residual_weight",
    "residual_until_within",
    "transfer_horizon",
    "log_reward_from_within",
    "final_success_weight",
    "action_rate_weight",
    "action_rate_dims",
    "patience",
    "stop_when_held",
    "budget_bank",
    "persist_below",
    "persist_draw",
    "experience",
    "experience_rows",
)
"""The fields that are not the paper's; a config with all of them at their defaults plans as before."""

PAPER = PlannerConfig(name="paper")
PRESETS: dict[str, PlannerConfig] = {
    "paper": PAPER,
    "paper-era": PAPER.with_overrides(iterations=40, forget_frac=0.3, name="paper-era"),
    "two-egg": PAPER.with_overrides(iterations=80, population=2000, name="two-egg"),
    "pen-spin": PAPER.with_overrides(iterations=80, population=4000, name="pen-spin"),
    "humanoid": PAPER.with_overrides(
        horizon=40,
        iterations=40,
        population=1020,
        elite_frac=1 / 51,
        schedule="constant",
        tau_scaler=1.02,
        mask_after_termination=True,
        name="humanoid",
    ),
    # a 2-core laptop: 1/25 of the paper's rollouts (about 0.8M environment steps per 50-step episode)
    "quick": PAPER.with_overrides(horizon=10, iterations=8, population=200, name="quick"),
    # quick's search with an adaptive budget: a plan stops after 3 iterations without improvement
    # or once it holds the goal over its horizon, and later plans that still improve spend the
    # saved iterations (the frontier's candidate; its population is set by the budget)
    "adaptive": PAPER.with_overrides(
        horizon=10, iterations=8, population=200, patience=3, stop_when_held=True, budget_bank=True, name="adaptive"
    ),
    # adaptive, with iCEM's time-correlated noise (exponent 2.5; sparse noise then picks whole
    # action dimensions) and its 5 best sequences shifted to seed the next step: the screen's best
    # on the two tasks quick fails (PenHandOver, EggCatchUnderarm) at 0.5M steps per episode
    "icem": PAPER.with_overrides(
        horizon=10,
        iterations=8,
        population=200,
        patience=3,
        stop_when_held=True,
        budget_bank=True,
        noise_exponent=2.5,
        keep_elites=5,
        name="icem",
    ),
    # a 20-step horizon over 5 cubic knots, coloured noise and elites carried across steps: screened
    # at 0.5M steps on EggHandOver and PenHandOver and left behind (see the README's frontier)
    "spline": PAPER.with_overrides(
        horizon=20,
        iterations=4,
        population=120,
        elite_frac=0.1,
        knots=5,
        interpolation="cubic",
        noise_exponent=2.0,
        keep_elites=4,
        name="spline",
    ),
    # ablations of section 5.3: modification 1 only; 1 + 2; all three (= paper)
    "ablation-mod1": PAPER.with_overrides(carry_over=False, noise_frac=1.0, name="ablation-mod1"),
    "ablation-mod12": PAPER.with_overrides(noise_frac=1.0, name="ablation-mod12"),
    "ablation-full": PAPER.with_overrides(name="ablation-full"),
    # baselines
    "mppi": PAPER.with_overrides(method="mppi", kappa=1.0, carry_over=False, noise_frac=1.0, name="mppi"),
    "mppi-kappa20": PAPER.with_overrides(
        method="mppi", kappa=20.0, carry_over=False, noise_frac=1.0, name="mppi-kappa20"
    ),
    "random-shooting": PAPER.with_overrides(
        iterations=1, schedule="constant", carry_over=False, name="random-shooting"
    ),
}


def scaled_to_budget(
    config: PlannerConfig, sim_steps: float, episode_steps: int, strict: bool = False
) -> PlannerConfig:
    """``config`` with the population that brings an episode closest to ``sim_steps`` simulated
    environment steps (everything else unchanged), named ``{name}@{budget}`` (``quick@0.5M``).

    Scaling the population keeps the horizon and the iteration schedule, the two settings that
    decide what a plan can see and how far it is optimised, as they were tuned. Below the smallest
    population that keeps an elite, that population is taken and the iteration schedule's N_i is
    lowered instead (to 1 at the least), so a small budget is still kept and methods compared at
    one budget really get the same (TOPDM's floor is 11 rollouts, MPPI's 2: keeping TOPDM's
    floor would hand it several times MPPI's steps). ``strict`` refuses a budget that even one
    iteration of the smallest population overshoots by half, naming the least: a budget a person
    typed (0.5 for 0.5e6), where the experiments' tiny test budgets want the floor. What an
    episode simulated is recorded in its demonstration either way.
    """
    # steps grow (about) in proportion to the population: search valid populations near the ratio
    estimate = config.population * sim_steps / config.nominal_sim_steps(episode_steps)
    best, best_error = None, np.inf
    population, last = max(2, int(0.8 * estimate)), int(1.2 * estimate) + 2
    while population <= last or (best is None and population <= 100_000):
        try:
            candidate = config.with_overrides(population=population)
        except ValueError:  # too few rows for the elites, or elites that do not divide them
            population += 1
            continue
        error = abs(candidate.nominal_sim_steps(episode_steps) - sim_steps)
        if error < best_error:
            best, best_error = candidate, error
        population += 1
    if best is None:
        raise ValueError(f"no population brings {config.name} to {sim_steps:g} steps per episode")
    if best.nominal_sim_steps(episode_steps) > sim_steps:  # the smallest population is still too many
        fewer = (best.with_overrides(iterations=n) for n in range(best.iterations, 0, -1))
        best = min(fewer, key=lambda c: (abs(c.nominal_sim_steps(episode_steps) - sim_steps), -c.iterations))
    least = best.nominal_sim_steps(episode_steps)
    if strict and least > 1.5 * sim_steps:
        raise ValueError(
            f"{sim_steps:g} simulated steps per episode is below the least {config.name} can plan a"
            f" {episode_steps}-step episode with: {least:,} ({best.population} rollouts, N_i {best.iterations})"
        )
    return best.with_overrides(name=f"{config.name.split('@')[0]}@{budget_label(sim_steps)}")


def budget_label(sim_steps: float) -> str:
    """``500000`` -> ``"0.5M"``."""
    return f"{sim_steps / 1e6:g}M"


def preset(name: str, /, **overrides: object) -> PlannerConfig:
    """A named preset; with overrides, named after them too (``quick+horizon=5``) unless they name
    it, so runs with other settings never share a file name with the preset's own runs."""
    try:
        base = PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown planner preset {name!r}; known: {', '.join(PRESETS)}") from None
    if not overrides:
        return base
    label = "+".join(f"{key}={value}" for key, value in sorted(overrides.items()))
    return base.with_overrides(**{"name": f"{name}+{label}", **overrides})
