"""The declaration machinery of a task: reward terms and observation terms, each declared once.

A task lists its reward as a tuple of :class:`RewardTerm` (name, default scale, the function
that evaluates it on the step's :class:`StepContext`) and each observation group as a tuple
of :class:`ObsTerm` (name, width, scale, noise, unit, getter). From those lists come:

- the scales config (:func:`scales_config`): one float field per term, so every term has its
  CLI flag ``--env.rewards.scales.<name>`` and is saved with the run;
- the rows of the stacked reward terms (:class:`RewardTable`), the episode sums and logs: only
  terms with a non-zero scale are computed (plus the task's tracking term, for its metric);
- the observation vectors (:func:`concat`) and their named layout (:func:`layout`), which
  ``describe``, the checkpoints, the ONNX metadata and the warm start read;
- the failure causes of a step and their logs, from a tuple of :class:`TerminationTerm`
  (the env adds ``unstable`` from the world and ``time_out``).

mjlab's manager-based task configs (``RewardTermCfg``, ``ObsTerm``) are the anchor; here a
term's function is a binding of a pure function over batched tensors (``tasks/rewards.py``),
testable without an env.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, Any

import torch
import tyro

if TYPE_CHECKING:
    from dexdribbler.sim.state import Kinematics


@dataclass
class StepContext:
    """What a term reads at one step.

    Attributes:
        env: the env: its constants (default pose, soft joint limits, contact columns, cfg), the
            commands and the buffers of the step before (last action, targets, joint velocity).
        s: the state after the physics step (``sim/state.py``; a ``Snapshot`` for reward
            terms, ``Kinematics`` at least for observation terms).
        feet_idx: (N, feet) the feet's gait indices of this step.
        actions: (N, joints) this step's clipped actions (reward terms only).
        target: (N, joints) this step's joint targets (reward terms only).
        desired_contact: (N, feet) the gait clock's desired contact states (reward terms only).
        params: (N, P) the DR parameters, normalised (privileged observation terms only).
    """

    env: Any
    s: Kinematics
    feet_idx: torch.Tensor
    actions: torch.Tensor | None = None
    target: torch.Tensor | None = None
    desired_contact: torch.Tensor | None = None
    params: torch.Tensor | None = None

    @property
    def state(self) -> Any:
        """The task's state between steps (``env.state``, ``tasks/task_state.py``)."""
        return self.env.state

    @property
    def speed_width(self) -> float:
        """k^2, k the robot's ``speed_scale``: the factor on the widths (m/s)^2 of the velocity
        tracking kernels, so that a robot whose commands are k times the Go1's is paid for
        tracking as the Go1 is (the Go1's 1)."""
        return self.env.robot.speed_scale**2


@dataclass(frozen=True)
class RewardTerm:
    """One reward term.

    Attributes:
        name: the term's name (its scale's field, its log key ``Episode_Reward/<name>``).
        scale: default scale; the env multiplies it by the control period dt.
        func: the term's value (N,) on a :class:`StepContext`.
        doc: one line for ``--help``: the equation and where it comes from.
    """

    name: str
    scale: float
    func: Callable[[StepContext], torch.Tensor]
    doc: str = ""


@dataclass(frozen=True)
class TerminationTerm:
    """One failure cause of an episode.

    Attributes:
        name: the cause's name (its log key ``Episode_Termination/<name>``).
        func: (N,) bool, where the cause ends the episode this step, on a :class:`StepContext`.
        doc: one line: the rule and where it comes from.
    """

    name: str
    func: Callable[[StepContext], torch.Tensor]
    doc: str = ""


@dataclass(frozen=True)
class ObsTerm:
    """One named block of an observation vector.

    Attributes:
        name: block name.
        width: number of values.
        scale: factor applied to the raw quantity.
        noise: half-width of the uniform noise added after scaling (policy group only).
        unit: unit of the raw quantity.
        get: the raw quantity on a :class:`StepContext`, (N, width); None: the block's values
            come with the getter of a block before it, which returns them all at once (e.g. the
            DR parameters, one tensor, named per parameter).
    """

    name: str
    width: int
    scale: float = 1.0
    noise: float = 0.0
    unit: str = "-"
    get: Callable[[StepContext], torch.Tensor] | None = dataclasses.field(default=None, compare=False, repr=False)


def reward_term(scale: float, fn: Callable[..., torch.Tensor], bind: Callable[[StepContext], torch.Tensor],
                name: str | None = None, doc: str | None = None) -> RewardTerm:  # fmt: skip
    """A term that evaluates the pure function ``fn`` through ``bind``, named after ``fn`` unless
    ``name`` is given and documented by ``doc`` or else the first line of ``fn``'s docstring (a
    function that serves several terms reads differently in each: give each its ``doc``)."""
    return RewardTerm(name or fn.__name__, scale, bind, doc or (fn.__doc__ or "").strip().split("\n")[0])


def scales_config(class_name: str, terms: tuple[RewardTerm, ...], module: str, doc: str) -> type:
    """A frozen dataclass with one float field per term (default: its scale, help: its doc), in
    the order of ``terms``, and ``items()`` -> [(name, scale)]."""
    names = [t.name for t in terms]
    if len(set(names)) != len(names):
        raise ValueError(f"{class_name}: reward term names repeat: {names}")
    spec = [
        (t.name, Annotated[float, tyro.conf.arg(help=t.doc or None)], dataclasses.field(default=float(t.scale)))
        for t in terms
    ]

    def items(self: Any) -> list[tuple[str, float]]:
        return [(f.name, getattr(self, f.name)) for f in dataclasses.fields(self)]

    cls = dataclasses.make_dataclass(class_name, spec, frozen=True, namespace={"__doc__": doc, "items": items})
    cls.__module__ = module
    return cls


class RewardTable:
    """The computed rows of a task's reward: the terms with a non-zero scale, in declaration
    order, and their weights scale x dt split into the positive and the negative group.

    ``always``: terms computed at scale 0 too (weight 0), for a metric that reads them.
    """

    def __init__(
        self,
        terms: tuple[RewardTerm, ...],
        scales: Any,
        dt_s: float,
        device: torch.device,
        always: tuple[str, ...] = (),
    ) -> None:
        table = dict(scales.items())
        unknown = set(table) ^ {t.name for t in terms}
        if unknown:
            raise ValueError(f"the scales {sorted(table)} do not match the task's reward terms ({sorted(unknown)})")
        self.terms = tuple(t for t in terms if table[t.name] != 0.0 or t.name in always)
        """The computed terms, in declaration order (the rows of :meth:`stack`)."""
        self.names = [t.name for t in self.terms]
        """Their names."""
        weights = torch.tensor([table[n] * dt_s for n in self.names], device=device)
        self.positive_w = weights.clamp_min(0.0)
        """(T,) scale x dt of the terms with a positive scale, 0 elsewhere."""
        self.negative_w = weights.clamp_max(0.0)
        """(T,) scale x dt of the terms with a negative scale, 0 elsewhere."""

    def stack(self, ctx: StepContext) -> torch.Tensor:
        """(T, N) every computed term, term-major (stacking (N,) tensors along a new first dim
        is a plain copy of each, several times faster on the CPU than interleaving them)."""
        return torch.stack([t.func(ctx) for t in self.terms])

    def row(self, name: str) -> int:
        """The row of the term ``name`` (a :class:`KeyError` naming the computed ones if it is not)."""
        if name not in self.names:
            raise KeyError(f"reward term {name!r} is not computed (scale 0?); computed: {self.names}")
        return self.names.index(name)


def concat(terms: tuple[ObsTerm, ...], ctx: StepContext) -> torch.Tensor:
    """(N, width) the raw values of every block, in order (scales are applied by the caller)."""
    return torch.cat([t.get(ctx) for t in terms if t.get is not None], dim=-1)


def layout(terms: tuple[ObsTerm, ...]) -> list[tuple[str, slice, ObsTerm]]:
    """(name, slice, term) for each block."""
    out, start = [], 0
    for term in terms:
        out.append((term.name, slice(start, start + term.width), term))
        start += term.width
    return out


def width(terms: tuple[ObsTerm, ...]) -> int:
    return sum(t.width for t in terms)


def scale_vector(terms: tuple[ObsTerm, ...], attr: str, device: torch.device | None = None) -> torch.Tensor:
    """A (width,) tensor with each block's ``scale`` or ``noise`` repeated over its values."""
    return torch.cat([torch.full((t.width,), float(getattr(t, attr))) for t in terms]).to(device)


def without_noise(terms: tuple[ObsTerm, ...]) -> tuple[ObsTerm, ...]:
    """The same blocks with noise 0 (the critic's copy of the policy step)."""
    return tuple(dataclasses.replace(t, noise=0.0) for t in terms)
