"""Runs: the designs × machines × profiles of one call, broadcast once, the same way everywhere.

Every entry point that takes runs (simulate, evaluate, the backends, load sets, sweeps) accepts a
design or a list, a machine or a list and a profile or a list; Runs.of is the one rule that turns
them into runs of one length: a design or a machine given once is repeated against a list of the
other, and a list of profiles against a single (design, machine) pair; a single profile (None: the
paper's ramp) is shared. Profiles simulated together share duration_s (one time base per batch).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Sequence

from twin.core.design import Design
from twin.core.errors import InputError
from twin.core.machine import Machine
from twin.core.profiles import SpinProfile


def pairs(designs: Sequence[Design], machines: Sequence[Machine]) -> tuple[list[Design], list[Machine]]:
    """Designs and machines of equal length: either given once is repeated against the other."""
    designs, machines = list(designs), list(machines)
    if len(designs) == 1 and len(machines) > 1:
        designs = designs * len(machines)
    if len(machines) == 1 and len(designs) > 1:
        machines = machines * len(designs)
    if len(designs) != len(machines):
        raise InputError(f"got {len(designs)} designs and {len(machines)} machines; give one or the same number")
    return designs, machines


def profiles_for(profile: SpinProfile | Sequence[SpinProfile] | None, n: int) -> list[SpinProfile]:
    """One profile per (design, machine) pair: a single profile (None: the paper's ramp) is shared.

    A list gives each pair its own drive (e.g. a fitted ramp time constant); all must share
    duration_s so the batch has one time base.
    """
    if profile is None or isinstance(profile, SpinProfile):
        return [profile or SpinProfile()] * n
    profiles = list(profile)
    if len(profiles) == 1:
        profiles = profiles * n
    if len(profiles) != n:
        raise InputError(f"got {len(profiles)} profiles for {n} designs; give one or the same number")
    if len({p.duration_s for p in profiles}) > 1:
        raise InputError("profiles simulated together must share duration_s")
    return profiles


@dataclasses.dataclass(frozen=True, eq=False)
class Runs:
    """Runs of one length: the i-th design on the i-th machine through the i-th profile."""

    designs: tuple[Design, ...]
    machines: tuple[Machine, ...]
    profiles: tuple[SpinProfile, ...]

    def __post_init__(self):
        for name in ("designs", "machines", "profiles"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        if not len(self.designs) == len(self.machines) == len(self.profiles):
            raise ValueError("Runs needs designs, machines and profiles of one length")  # a bug, not an input

    @classmethod
    def of(cls, designs: Sequence[Design] | Design | None, machines: Sequence[Machine] | Machine | None,
           profile: SpinProfile | Sequence[SpinProfile] | None = None, design: Design | None = None,
           machine: Machine | None = None) -> Runs:
        """The broadcast (see the module); design, machine: what None stands for (a model's own design,
        the default machine: twin.model.twin_model.default_machine)."""
        designs = [design] if designs is None else [designs] if isinstance(designs, Design) else list(designs)
        machines = [machine] if machines is None else [machines] if isinstance(machines, Machine) else list(machines)
        if any(d is None for d in designs) or any(m is None for m in machines):
            raise ValueError("Runs.of needs the default design and machine to stand for None")
        designs, machines = pairs(designs, machines)
        if not (profile is None or isinstance(profile, SpinProfile)) and len(designs) == 1 and len(profile) > 1:
            designs, machines = designs * len(profile), machines * len(profile)
        return cls(designs, machines, profiles_for(profile, len(designs)))

    def __len__(self) -> int:
        return len(self.designs)

    def __getitem__(self, rows: slice) -> Runs:
        return Runs(self.designs[rows], self.machines[rows], self.profiles[rows])

    def take(self, rows: Sequence[int]) -> Runs:
        """The runs at these positions, in that order."""
        return Runs([self.designs[i] for i in rows], [self.machines[i] for i in rows],
                    [self.profiles[i] for i in rows])

    def chunks(self, size: int) -> Iterator[Runs]:
        """Consecutive runs of at most size each."""
        for start in range(0, len(self), size):
            yield self[start:start + size]

    def lists(self) -> tuple[list[Design], list[Machine], list[SpinProfile]]:
        return list(self.designs), list(self.machines), list(self.profiles)

    @property
    def shared_profile(self) -> SpinProfile | None:
        """The profile every run has (one object to ship to a worker), else None."""
        first = self.profiles[0] if self.profiles else None
        return first if first is not None and all(p is first for p in self.profiles) else None

    def distinct_profiles(self) -> list[SpinProfile]:
        return list(dict.fromkeys(self.profiles))
