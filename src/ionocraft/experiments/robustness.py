"""The robustness study (beyond the paper): the effects the paper did not model, flown.

The question (issue 30): does learned control keep working where a controller designed for
the nominal robot stops? Each effect of :mod:`ionocraft.effects` at each of its strengths, and
the robot without any ("none"), on each preset, is flown by every controller of the
``[robustness]`` section, as one MBRL unit per controller:

    robustness/<preset>/<effect>_<strength>/<controller>/seed<k>      (none: .../none/...)

A unit is an ordinary MBRL run (:func:`ionocraft.experiments.units.mbrl_unit`) whose robot
table is the effect's (:func:`ionocraft.effects.effect_table`): its learned agents train on
the perturbed robots' own flight data, and its references fly the same robots with the same
start states and noise streams. The hand-designed references (``stabilised``, a distilled
``student=PATH``) are designed or trained on the nominal robot and know nothing of the effect;
``oracle`` plans over the true, perturbed simulator.

Section keys (``[robustness]`` of the reproduction's configuration)::

    presets, effects, strengths   what to fly ("none" is always flown too)
    condition                     the MBRL condition (default "variation": beta and drag
                                  spreads are drawn per robot there)
    seeds                         seeds of every unit
    base                          MBRL keys on top of [mbrl.base] for every unit (sizes)
    [[robustness.controllers]]    name, presets, references, overrides (MBRL keys),
                                  per-preset overrides ``preset_overrides.<preset>``, and
                                  ``strengths`` (default: the section's; "none" always)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ionocraft.runtime.config import ConfigError, deep_merge
from ionocraft.runtime.executor import Unit

NONE = "none"
"""The robot without any of the effects: the study's baseline."""


@dataclass(frozen=True)
class RobustnessController:
    """One controller of the study: an MBRL run's keys (``overrides``) and its references."""

    name: str
    presets: list[str] = field(default_factory=lambda: ["paper", "physical"])
    references: list[str] = field(default_factory=list)
    overrides: dict[str, Any] = field(default_factory=dict)
    preset_overrides: dict[str, dict[str, Any]] = field(default_factory=dict)
    strengths: list[str] | None = None  # None: the section's (a costly learner: fewer)

    def __post_init__(self) -> None:
        from ionocraft.effects import STRENGTHS

        if self.strengths is not None and not set(self.strengths) <= set(STRENGTHS):
            raise ConfigError(f"robustness.controllers[{self.name}].strengths: must be names "
                              f"from {list(STRENGTHS)}, got {self.strengths}")
        if not self.name.replace("_", "").isalnum():
            raise ConfigError(f"robustness.controllers.name must be alphanumeric/underscore: "
                              f"{self.name!r}")
        unknown = sorted(set(self.preset_overrides) - set(self.presets))
        if unknown:
            raise ConfigError(f"robustness.controllers[{self.name}].preset_overrides: "
                              f"{unknown} not in its presets {self.presets}")


@dataclass(frozen=True)
class RobustnessSection:
    """``[robustness]``: the study's robots, controllers and sizes (module docstring)."""

    presets: list[str] = field(default_factory=lambda: ["paper", "physical"])
    effects: list[str] = field(default_factory=lambda: ["beta", "drag", "com", "thruster",
                                                        "tether"])
    strengths: list[str] = field(default_factory=lambda: ["low", "mid", "high"])
    condition: str = "variation"
    seeds: list[int] = field(default_factory=lambda: [0])
    base: dict[str, Any] = field(default_factory=dict)
    controllers: list[RobustnessController] = field(default_factory=list)

    def __post_init__(self) -> None:
        from ionocraft.effects import EFFECTS, STRENGTHS

        for key, values, known in (("effects", self.effects, EFFECTS),
                                   ("strengths", self.strengths, STRENGTHS)):
            bad = sorted(set(values) - set(known))
            if bad or len(set(values)) != len(values):
                raise ConfigError(f"robustness.{key}: must be distinct names from "
                                  f"{list(known)}, got {values}")
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ConfigError(f"robustness.seeds must be distinct and non-empty, got "
                              f"{self.seeds}")
        names = [(c.name, p) for c in self.controllers for p in c.presets]
        if len(set(names)) != len(names):
            raise ConfigError(f"robustness.controllers: a name flies each preset once, got "
                              f"{sorted(names)}")
        for c in self.controllers:  # a controller's other presets are skipped, not errors
            bad = sorted(set(c.presets) - {"paper", "physical"})
            if bad:
                raise ConfigError(f"robustness.controllers[{c.name}].presets: unknown {bad}")

    def robots(self, preset: str, strengths: list[str] | None = None) -> (
        list[tuple[str, dict[str, Any]]]
    ):
        """(label, robot table) of every robot the study flies on ``preset`` (``strengths``:
        only those of the section's strengths)."""
        from ionocraft.effects import effect_table

        out: list[tuple[str, dict[str, Any]]] = [(NONE, {})]
        for effect in self.effects:
            for strength in self.strengths:
                if strengths is not None and strength not in strengths:
                    continue
                table = effect_table(effect, strength, preset)
                out.append((f"{effect}_{strength}", {k: _plain(v) for k, v in table.items()}))
        return out

    def units(self, mbrl_base: dict[str, Any], reference_trials: int | None) -> list[Unit]:
        """Every unit of the study (validated: a bad key raises naming its unit)."""
        from ionocraft.experiments.reproduce_config import _mbrl_dict

        units = []
        for preset in self.presets:
            for ctrl in self.controllers:
                if preset not in ctrl.presets:
                    continue
                for label, robot in self.robots(preset, ctrl.strengths):
                    over = deep_merge(deep_merge(self.base, ctrl.overrides),
                                      ctrl.preset_overrides.get(preset, {}))
                    for seed in self.seeds:
                        key = f"robustness/{preset}/{label}/{ctrl.name}/seed{seed}"
                        data = deep_merge(deep_merge(mbrl_base, over),
                                          {"preset": preset, "robot": robot,
                                           "condition": self.condition, "seed": seed})
                        c = _mbrl_dict(data, key)
                        cost = 5.0 + c["n_robots"] * (c["n_trials"] + 1) * c["max_steps"] / 2000
                        units.append(Unit(key, "ionocraft.experiments.units:mbrl_unit",
                                          {"config": c, "references": ctrl.references,
                                           "reference_trials": reference_trials}, cost=cost))
        return units


def _plain(value: Any) -> Any:
    """Tuples (and nested tuples) as lists, as a configuration file holds them."""
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    return value
