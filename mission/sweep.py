"""Sweeps: a base scenario and a set of changed fields, expanded into runs with stable ids.

Pure: parsing and validating a SWEEP.toml's data, expanding grids and random draws into
resolved scenarios, the id of a run, and the result row of a plan or an error. Executing the
runs (Dask), the results file and plots are in `gcs.sweep`.

SWEEP.toml (documented in docs/sweep.md):

    [sweep]
    name = "deployments"          # optional, default: the file's stem
    base = "scenario.toml"        # optional scenario file, relative to the sweep file
    seed = 0                      # seed of the random draws
    draws = 200                   # number of random draws (0 or absent: no random part)
    replay = false                # also fly every plan on mock vehicles (gcs replay)

    [base.time]                   # optional inline scenario tables, over the base file
    slots = 100

    [grid]                        # every combination of these values ...
    "time.slots" = [50, 100, 200]
    "uavs.energy_budget_j" = [15e3, 20e3, 30e3, 700e3]

    [random]                      # ... for each of `draws` random draws of these
    "sensors.seed" = { integers = [0, 1000000] }
    "uavs.max_range_m" = { uniform = [30.0, 60.0] }

Runs = max(draws, 1) x product of the grid's lengths. Random draw d uses the generator seeded
with (seed, d), so raising `draws` later keeps the first draws (and their ids) unchanged.
"""

from __future__ import annotations

import difflib
import hashlib
import itertools
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mission.errors import InfeasibleError, PlannerError, ScenarioError
from mission.fileio import read_toml
from mission.plan import Plan
from mission.scenario import Scenario, default_scenario, load_scenario, parse_scenario, scenario_fields

# Random distributions a [random] field may use: name -> number of arguments.
DISTRIBUTIONS: dict[str, int] = {"uniform": 2, "loguniform": 2, "integers": 2, "choice": -1}

# Columns of results.csv after run_id, index, label and the swept fields.
RESULT_COLUMNS: tuple[str, ...] = (
    "status",  # ok | infeasible | error
    "min_data_bits",
    "required_data_bits",
    "mean_crlb_m2",
    "uav1_energy_j",
    "max_energy_j",  # largest over all UAVs
    "energy_budget_j",
    "uav1_max_speed_mps",
    "active_constraints",  # of sub-problem 1, ";"-separated
    "solve_s",
    "replay",  # passed | failed (n) | error | "" when not replayed
    "error",
)

STATUS_OK = "ok"
STATUS_INFEASIBLE = "infeasible"
STATUS_ERROR = "error"


@dataclass(frozen=True, kw_only=True)
class RandomField:
    """One [random] field: `field` ("section.key") drawn from `distribution` with `args`."""

    field: str
    distribution: str
    args: tuple[Any, ...]

    def draw(self, rng: np.random.Generator) -> Any:
        a = self.args
        if self.distribution == "uniform":
            return float(rng.uniform(a[0], a[1]))
        if self.distribution == "loguniform":
            return float(math.exp(rng.uniform(math.log(a[0]), math.log(a[1]))))
        if self.distribution == "integers":  # inclusive of both ends, as a user reads [lo, hi]
            return int(rng.integers(a[0], a[1], endpoint=True))
        if self.distribution == "choice":
            return a[int(rng.integers(len(a)))]
        raise AssertionError(self.distribution)


@dataclass(frozen=True, kw_only=True)
class SweepSpec:
    """A validated sweep: base scenario, grid axes, random fields."""

    name: str
    base: Scenario
    grid: tuple[tuple[str, tuple[Any, ...]], ...]  # (field, values) in file order
    random: tuple[RandomField, ...]
    draws: int
    seed: int
    replay: bool = False

    @property
    def fields(self) -> tuple[str, ...]:
        """The swept fields, in the order of the results' columns: random ones, then the grid."""
        return tuple(r.field for r in self.random) + tuple(f for f, _ in self.grid)

    @property
    def size(self) -> int:
        return max(self.draws, 1) * math.prod(len(v) for _, v in self.grid)


@dataclass(frozen=True, kw_only=True)
class SweepRun:
    """One run: the swept fields' values and the resolved scenario. `run_id` hashes the
    resolved scenario, so the same run gets the same id in any sweep (resume key)."""

    index: int
    run_id: str
    values: tuple[tuple[str, Any], ...]
    scenario: Scenario
    label: str = ""


def run_id(scenario: Scenario) -> str:
    """Stable id of a resolved scenario: sha256 of its canonical JSON, 16 hex digits.

    The scenario's name is left out: it labels, it does not change the plan."""
    text = json.dumps(scenario.to_dict(), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def _split(path: str) -> tuple[str, str]:
    section, _, key = path.partition(".")
    return section, key


def _check_field_name(where: str, name: Any) -> str:
    valid = scenario_fields()
    if not isinstance(name, str) or name not in valid:
        close = difflib.get_close_matches(str(name), valid, n=1, cutoff=0.6)
        hint = f"; did you mean '{close[0]}'?" if close else " (see `gcs scenario` for the fields)"
        raise ScenarioError(f"{where}: unknown scenario field '{name}'{hint}")
    return name


def apply_values(base: Scenario, values: Sequence[tuple[str, Any]], *, name: str | None = None) -> Scenario:
    """The base scenario with fields ("section.key", value) changed, validated. A bad value
    raises ScenarioError naming the field."""
    sections: dict[str, dict[str, Any]] = {}
    for path, value in values:
        section, key = _split(path)
        sections.setdefault(section, {})[key] = value
    scenario = base.with_values(**sections) if sections else base
    if name is not None and name != scenario.name:
        scenario = parse_scenario(scenario.to_dict(), name=name)
    return scenario


def _parse_random(key: str, value: Any) -> RandomField:
    where = f"[random] \"{key}\""
    if not isinstance(value, Mapping) or len(value) != 1:
        raise ScenarioError(f"{where}: expected one distribution, e.g. {{ uniform = [lo, hi] }}; one of {', '.join(DISTRIBUTIONS)}")
    (dist, args), = value.items()
    if dist not in DISTRIBUTIONS:
        raise ScenarioError(f"{where}: unknown distribution '{dist}'; one of {', '.join(DISTRIBUTIONS)}")
    if not isinstance(args, list) or not args:
        raise ScenarioError(f"{where}: {dist} expects a list of values, got {args!r}")
    n = DISTRIBUTIONS[dist]
    if n > 0:
        if len(args) != n or not all(isinstance(a, (int, float)) and not isinstance(a, bool) for a in args):
            raise ScenarioError(f"{where}: {dist} expects [lo, hi] numbers, got {args!r}")
        if not args[0] <= args[1]:
            raise ScenarioError(f"{where}: {dist} needs lo <= hi, got {args!r}")
        if dist == "integers" and not all(float(a).is_integer() for a in args):
            raise ScenarioError(f"{where}: integers expects whole numbers, got {args!r}")
        if dist == "integers":
            args = [int(a) for a in args]
        if dist == "loguniform" and args[0] <= 0:
            raise ScenarioError(f"{where}: loguniform needs lo > 0, got {args!r}")
    return RandomField(field=key, distribution=dist, args=tuple(args))


def parse_sweep(data: Mapping[str, Any], *, base_dir: Path | None = None, name: str = "sweep") -> SweepSpec:
    """Validate a sweep's TOML-shaped data. Every error is a ScenarioError naming the table and
    field; each run's scenario is built once here, so a bad value fails before anything runs."""
    allowed = {"sweep", "base", "grid", "random"}
    for key in data:
        if key not in allowed:
            raise ScenarioError(f"unknown table [{key}]; a sweep has [sweep], [base], [grid], [random]")
    head = data.get("sweep", {})
    if not isinstance(head, Mapping):
        raise ScenarioError("[sweep]: expected a table")
    head_keys = {"name", "base", "seed", "draws", "replay"}
    for key in head:
        if key not in head_keys:
            raise ScenarioError(f"[sweep]: unknown key '{key}'; valid: {', '.join(sorted(head_keys))}")
    name = head.get("name", name)
    if not isinstance(name, str) or not name:
        raise ScenarioError(f"[sweep] name: expected a non-empty string, got {name!r}")
    seed = head.get("seed", 0)
    draws = head.get("draws", 0)
    for key, value in (("seed", seed), ("draws", draws)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ScenarioError(f"[sweep] {key}: expected a whole number >= 0, got {value!r}")
    replay = head.get("replay", False)
    if not isinstance(replay, bool):
        raise ScenarioError(f"[sweep] replay: expected true or false, got {replay!r}")

    # Base: the file (if any), then the inline tables over it.
    if "base" in head:
        if not isinstance(head["base"], str):
            raise ScenarioError(f"[sweep] base: expected a scenario file path, got {head['base']!r}")
        path = Path(head["base"])
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        base = load_scenario(path)
    else:
        base = default_scenario()
    inline = data.get("base", {})
    if not isinstance(inline, Mapping):
        raise ScenarioError("[base]: expected scenario tables, e.g. [base.time]")
    try:
        if inline:
            merged = base.to_dict()
            for section, values in inline.items():
                if not isinstance(values, Mapping):
                    raise ScenarioError(f"[base.{section}]: expected a table of fields")
                if section not in merged:
                    parse_scenario({section: {}})  # raises the scenario's own "unknown section" message
                merged[section] = {**merged[section], **values}
                if section == "sensors" and "positions_m" not in values and ("count" in values or "seed" in values):
                    merged[section].pop("positions_m", None)  # a count or seed asks for a random layout
            base = parse_scenario(merged, name=name)
        else:
            base = parse_scenario(base.to_dict(), name=name)
    except ScenarioError as exc:
        raise ScenarioError(f"[base]: {exc}") from None

    grid_data = data.get("grid", {})
    if not isinstance(grid_data, Mapping):
        raise ScenarioError("[grid]: expected a table of \"section.key\" = [values]")
    grid: list[tuple[str, tuple[Any, ...]]] = []
    for key, values in grid_data.items():
        _check_field_name("[grid]", key)
        if not isinstance(values, list) or not values:
            raise ScenarioError(f"[grid] \"{key}\": expected a non-empty list of values, got {values!r}")
        grid.append((key, tuple(values)))
    rand_data = data.get("random", {})
    if not isinstance(rand_data, Mapping):
        raise ScenarioError("[random]: expected a table of \"section.key\" = { distribution = [...] }")
    random = tuple(_parse_random(_check_field_name("[random]", k), v) for k, v in rand_data.items())
    if random and draws == 0:
        raise ScenarioError("[sweep] draws: [random] fields need draws >= 1")
    if draws and not random:
        raise ScenarioError("[sweep] draws: no [random] fields to draw")
    both = {f for f, _ in grid} & {r.field for r in random}
    if both:
        raise ScenarioError(f"[grid] \"{sorted(both)[0]}\": also in [random]; sweep a field in one of them")
    spec = SweepSpec(name=name, base=base, grid=tuple(grid), random=random, draws=draws, seed=seed, replay=replay)
    if spec.size > 1_000_000:
        raise ScenarioError(f"[grid]: {spec.size} runs; more than a million is surely a mistake")
    return spec


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a SWEEP.toml; errors name the file and the field."""
    p = Path(path)
    data = read_toml(p, "sweep")
    try:
        return parse_sweep(data, base_dir=p.parent, name=p.stem)
    except ScenarioError as exc:
        raise ScenarioError(f"{p}: {exc}") from None


def _fmt(value: Any) -> str:
    return repr(value) if isinstance(value, float) else str(value)


def expand(spec: SweepSpec) -> tuple[SweepRun, ...]:
    """Every run of the sweep, resolved and validated, in a stable order (draw-major). Runs
    that resolve to the same scenario (equal grid values, colliding draws) are kept once."""
    runs: list[SweepRun] = []
    seen: set[str] = set()
    grid_fields = [f for f, _ in spec.grid]
    combos = list(itertools.product(*(v for _, v in spec.grid)))
    for d in range(max(spec.draws, 1)):
        rng = np.random.default_rng([spec.seed, d])
        drawn = [(r.field, r.draw(rng)) for r in spec.random]
        for combo in combos:
            values = tuple(drawn) + tuple(zip(grid_fields, combo))
            try:
                scenario = apply_values(spec.base, values)
            except ScenarioError as exc:
                where = ", ".join(f"{f} = {_fmt(v)}" for f, v in values)
                raise ScenarioError(f"run {len(runs) + 1} ({where}): {exc}") from None
            rid = run_id(scenario)
            if rid in seen:
                continue
            seen.add(rid)
            runs.append(SweepRun(index=len(runs), run_id=rid, values=values, scenario=scenario))
    return tuple(runs)


def make_run(index: int, base: Scenario, values: Sequence[tuple[str, Any]], *, label: str = "") -> SweepRun:
    """A single run outside a SWEEP.toml (the reproduction's studies use these)."""
    scenario = apply_values(base, values)
    return SweepRun(index=index, run_id=run_id(scenario), values=tuple(values), scenario=scenario, label=label)


# --- result rows -------------------------------------------------------------------------------


def columns(fields: Sequence[str]) -> tuple[str, ...]:
    """The header of results.csv for a sweep over `fields`."""
    return ("run_id", "index", "label", *fields, *RESULT_COLUMNS)


def _num(x: float | None) -> str:
    return "" if x is None else repr(float(x))


def run_fields(run: SweepRun) -> dict[str, str]:
    """The row cells that name a run: run_id, index, label and the swept fields' values."""
    row = {"run_id": run.run_id, "index": str(run.index), "label": run.label}
    for f, v in run.values:
        row[f] = json.dumps(v) if isinstance(v, (list, dict)) else _fmt(v)
    return row


def plan_row(run: SweepRun, plan: Plan, *, solve_s: float, replay: str = "") -> dict[str, str]:
    """The results row of a planned run."""
    s = plan.summary
    mean_crlb = s.get("mean_crlb_m2")
    return {
        **run_fields(run),
        "status": STATUS_OK,
        "min_data_bits": _num(s["min_data_bits"]),
        "required_data_bits": _num(plan.scenario.sensors.min_data_bits),
        "mean_crlb_m2": _num(mean_crlb),
        "uav1_energy_j": _num(plan.uavs[0].energy_j),
        "max_energy_j": _num(max(u.energy_j for u in plan.uavs)),
        "energy_budget_j": _num(plan.scenario.uavs.energy_budget_j),
        "uav1_max_speed_mps": _num(plan.uavs[0].max_speed_mps),
        "active_constraints": ";".join(s.get("active_constraints", [])),
        "solve_s": _num(solve_s),
        "replay": replay,
        "error": "",
    }


def error_row(run: SweepRun, exc: BaseException, *, solve_s: float) -> dict[str, str]:
    """The results row of a run that raised: infeasible (the planner's verdict) or error."""
    status = STATUS_INFEASIBLE if isinstance(exc, InfeasibleError) else STATUS_ERROR
    message = str(exc) if isinstance(exc, PlannerError) else f"{type(exc).__name__}: {exc}"
    row = {c: "" for c in RESULT_COLUMNS}
    row.update(
        {
            **run_fields(run),
            "status": status,
            "required_data_bits": _num(run.scenario.sensors.min_data_bits),
            "energy_budget_j": _num(run.scenario.uavs.energy_budget_j),
            "solve_s": _num(solve_s),
            "error": " ".join(message.split()),  # one line per row, whatever the message
        }
    )
    return row


__all__ = [
    "DISTRIBUTIONS",
    "RESULT_COLUMNS",
    "RandomField",
    "SweepSpec",
    "SweepRun",
    "run_id",
    "apply_values",
    "parse_sweep",
    "load_sweep",
    "expand",
    "make_run",
    "columns",
    "run_fields",
    "plan_row",
    "error_row",
]
