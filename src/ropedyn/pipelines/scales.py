"""How big a reproduction is (`Scale`, the named `SCALES`) and which runs it compares.

Shared by the reproduction (`ropedyn.pipelines.reproduce`) and its report
(`ropedyn.pipelines.reproduce_report`), so that neither imports the other's module for them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

STATE_SIZES = (10, 20, 50, 80, 160)
"""The paper's latent state sizes p: below 50 fails, 300+ adds cost without gain
(docs/design.md)."""
ACTION_SIZES = (2, 5, 10, 20, 80)
"""The paper's latent action sizes q: below 10 fails (docs/design.md)."""
COMPARED = ("lld", "global", "lld-noact", "lld-joint", "e2c", "e2c++")
"""The runs of the main comparison; they are also planned on multi-step goals."""
BEYOND = ("centreline",)
"""Models beyond the paper, trained with their family's settings and reported in their own
section beside `lld` and `copy`; planned on multi-step goals too, judged in no claim."""
SEALED_SEED = 2026
"""The seed of the sealed test file (docs/evaluation.md, "Which file chooses what"): the held-out
file of the `full` scale, whose numbers are reported and never used to choose anything."""


@dataclass(frozen=True)
class Scale:
    """How big a reproduction is: data, training budget, ablation grid, planning trials."""

    name: str
    preset: str
    transitions: int
    test_transitions: int
    epochs: dict[str, int] = field(default_factory=dict)
    """Maximum epochs per stage ('autoencoder', 'dynamics', 'joint'); absent: the preset's."""
    e2c_epochs: int = 40
    """Epochs of E2C and E2C++ (trained jointly, as in their paper)."""
    augment_world: int | None = None
    """Rigid copies per training episode (`train.augment_world`); None: the preset's."""
    state_sizes: tuple[int, ...] = STATE_SIZES
    action_sizes: tuple[int, ...] = ACTION_SIZES
    plan_trials: int = 100
    goal_trials: int = 20
    goal_steps: tuple[int, ...] = (3, 5)
    """k of the goals k actions away that the compared runs are planned on."""
    max_actions: int = 10
    """Actions the planner may take to reach a goal k actions away."""
    max_windows: int | None = None
    """Evaluation windows (evenly spaced); None: every window of the held-out file."""
    seed: int = 0
    test_seed: int | None = None
    """Seed of the held-out file; None: `seed + 1`."""
    sim: dict = field(default_factory=dict)
    """SimConfig fields changed from the defaults for this scale's data."""
    cem: dict = field(default_factory=dict)
    """CEMConfig fields changed from the planner's defaults (`ropedyn.planning.CEMConfig`)."""
    random_draws: int | None = None
    """Random on-rope actions per one-step trial, whose mean is the `random` reference; None:
    the planner's default."""

    def cem_config(self):
        """The planner's CEM settings at this scale: the defaults with `cem` applied."""
        from dataclasses import replace as changed

        from ropedyn.planning.cem import CEMConfig

        return changed(CEMConfig(), **self.cem)

    @property
    def held_out_seed(self) -> int:
        """The seed the held-out file DIR/data/test.h5 is simulated with."""
        return self.seed + 1 if self.test_seed is None else self.test_seed

    def sim_config(self):
        """The simulator settings of this scale's data: the defaults with `sim` applied."""
        from ropedyn.sim.config import SimConfig

        return SimConfig.from_dict({**SimConfig().to_dict(), **self.sim})

    def __post_init__(self) -> None:
        from ropedyn.config import PRESET_NAMES

        if self.preset not in PRESET_NAMES:
            raise ValueError(f"scale {self.name}: preset {self.preset!r} is no preset")
        numbers = ("transitions", "test_transitions", "plan_trials", "e2c_epochs", "max_actions")
        for name in (*numbers, *(("random_draws",) if self.random_draws is not None else ())):
            if getattr(self, name) < 1:
                raise ValueError(f"scale {self.name}: {name} must be at least 1")
        if self.augment_world is not None and self.augment_world < 0:
            raise ValueError(f"scale {self.name}: augment_world must be at least 0")
        if self.held_out_seed == self.seed:
            raise ValueError(
                f"scale {self.name}: the held-out file needs another seed than training"
            )
        try:
            self.cem_config()
        except (TypeError, ValueError) as error:
            raise ValueError(f"scale {self.name}: cem {self.cem}: {error}") from error
        if self.test_transitions < 11:
            raise ValueError(f"scale {self.name}: ten-step windows need 11+ held-out frames")


SCALES = {
    # The README's results: 20,000 transitions, the default preset's own schedule, reported on
    # the sealed test file (2,000 transitions of the sealed seed).
    "full": Scale("full", "default", 20_000, 2_000, test_seed=SEALED_SEED),
    # About 40 minutes on 2 cores with two jobs at a time (docs/results/README.md).
    "small": Scale(
        "small",
        "default",
        2_000,
        400,
        epochs={"autoencoder": 30, "dynamics": 20, "joint": 30},
        e2c_epochs=30,
        augment_world=0,  # its documented time is without copies (5 times the windows)
        plan_trials=30,
        goal_trials=8,
    ),
    # For tests: seconds, not results.
    "tiny": Scale(
        "tiny",
        "tiny",
        40,
        24,
        epochs={"autoencoder": 1, "dynamics": 1, "joint": 1},
        e2c_epochs=1,
        state_sizes=(8, 16),
        action_sizes=(4, 8),
        plan_trials=2,
        goal_trials=1,
        goal_steps=(2,),
        max_actions=3,
        max_windows=4,
        # the rope settles for at most 0.15 s after each action (the default allows 1 s): a
        # third of the simulation's cost, for a scale that checks the pipeline, not the physics
        sim={"settle_max_time": 0.15},
        # a small, short search and few random draws: a third of the planning stage's time
        cem={"population": 20, "elites": 5, "max_iterations": 3},
        random_draws=2,
    ),
}


def ablation_runs(scale: Scale) -> dict[str, dict[int, str]]:
    """'latent_state' / 'latent_action' -> size -> the run that has it (`lld` at the preset's)."""
    from ropedyn.config import get_preset

    m = get_preset(scale.preset).model_config
    state = {n: "lld" if n == m.latent_state else f"lld-p{n}" for n in scale.state_sizes}
    action = {n: "lld" if n == m.latent_action else f"lld-q{n}" for n in scale.action_sizes}
    return {"latent_state": state, "latent_action": action}
