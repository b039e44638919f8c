"""Force methods as objects: how the internal forces tau_0 of Eq. (20) are chosen (Hutter 2012, Sec. VI).

Each method is one class registered under its name (the scenario's `controller.force_method`): it checks the
configuration it needs, says whether the compiled tick has its closed form, and distributes the forces of a
`ForceProblem` through the allocator it is given (whose closed forms, QP and programs it may use). The built-in ones
are in hosc.forces.contact_forces; docs/extending.md shows how to add one.
"""

import abc
import dataclasses as dc
from typing import ClassVar

import numpy as np

FORCE_METHODS: dict[str, "ForceMethod"] = {}


@dc.dataclass(frozen=True)
class ForceProblem:
    """What a method distributes: F_s = F_sm + A tau_0 (Eq. 22), tau = tau_m + N_P tau_0 (Eq. 20)."""

    F_sm: np.ndarray  # motion forces (3c), Eq. (23)
    A: np.ndarray  # internal force map (3c x r), Eq. (21)
    tau_m: np.ndarray  # motion torques (12), Eq. (8)
    N_P: np.ndarray  # basis of the internal forces' torques (12 x r)
    frames: np.ndarray  # contact frames (c x 3 x 3): two tangents and the normal per support foot
    alphas: np.ndarray | None = None  # Eq. (28)'s geometric weights per support foot (c); None: all 1
    # The support feet (indices into them, sorted) that must carry no force: Eq. (33)'s distributions F^{i} and
    # F^{j} within the support, one foot in the static walk, a diagonal pair in a trot.
    unloaded: tuple[int, ...] | None = None
    # (29)'s closed-form tau_0 for this problem without `unloaded`, where the caller has it (the compiled tick).
    tangential_tau_0: np.ndarray | None = None
    F_desired: np.ndarray | None = None  # `selective`: the desired F_s of the selected feet (3k)
    selected_feet: list[int] | None = None  # `selective`: indices into the support feet


@dc.dataclass(frozen=True)
class Distribution:
    """A method's tau_0 and what happened computing it (the allocator keeps no counts: the controller does)."""

    tau_0: np.ndarray
    fallback: bool = False  # an optimizer failed and (29)'s solution was used
    status: str = "ok"
    torque_limited: bool = False  # (29) hit a torque limit and its QP gave the distribution (limit_torques)
    torque_infeasible: bool = False  # no distribution met every limit (the least excess was used)
    normal_limited: bool = False  # (29) pressed too lightly and its QP gave the distribution (unilateral)


class ForceMethod(abc.ABC):
    """A way of choosing tau_0; subclass it, set `name` and write `distribute`, and decorate it with @register."""

    name: ClassVar[str]
    # The compiled tick's code for this method's closed form (hosc.forces.force_kernels.METHOD_*), or None: the
    # tick hands the allocator F_sm, A and N_P and it calls `distribute`.
    closed_form: ClassVar[int | None] = None
    # Whether the closed form stays the tick's with limit_torques or unilateral, checked by the guard (the compiled
    # tick calls the allocator only where it misses a limit).
    guarded: ClassVar[bool] = False
    # Whether this is an optimizing program started from (29): the compiled tick then computes (29) for it.
    program: ClassVar[bool] = False
    # Whether a scenario may name it (`selective` needs desired forces, which no plan gives).
    scenario_choice: ClassVar[bool] = True

    def validate(self, config, field) -> None:  # noqa: B027 (optional: most methods check nothing more)
        """Raises ValueError for a configuration this method cannot run with; field(name) gives a field's path."""

    @abc.abstractmethod
    def distribute(self, allocator, problem: ForceProblem) -> Distribution:
        """tau_0 for the problem, without unloaded feet (see distribute_unloaded)."""

    def distribute_unloaded(self, allocator, problem: ForceProblem) -> Distribution:
        """tau_0 with the feet problem.unloaded carrying nothing (Eq. 33's F^{i}, F^{j}): (29) with them held at zero,
        within the limits the configuration asks for; programs override it with their own constrained program."""
        return allocator.Tangential(problem, unloaded=problem.unloaded)


def register(cls: type[ForceMethod]) -> type[ForceMethod]:
    """Class decorator: makes the method choosable by its name."""
    if not getattr(cls, "name", None):
        raise ValueError(f"{cls.__name__} needs a name to be registered as a force method")
    FORCE_METHODS[cls.name] = cls()
    return cls
