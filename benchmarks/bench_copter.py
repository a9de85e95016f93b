"""The copter benchmark: do our plans fly on time on a copter?

For the arducopter preset and the paper preset: plan (`gcs plan`), replay every UAV on the mock
flying ArduCopter's leg law (`gcs replay --leg-model arducopter`), and print the planned mission
time, each UAV's flown time (mission start to arrival at its landing point), the POP timing
errors (per UAV, the largest over the POPs: how far in time it was from being at its POP at the
POP time, gcs.checks.presence_error_s), the waypoints per UAV, and which replay checks
fail. Then the calibration table (benchmarks/bench_calibration.py).

Run: python benchmarks/bench_copter.py [--presets arducopter,paper] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs.checks import Options, flown_from_log, presence_error_s  # noqa: E402
from mission.items import MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_WAYPOINT  # noqa: E402
from mission.plan import Plan  # noqa: E402
from sitl_mock.frame import GeoFrame  # noqa: E402
from sitl_mock.log import read_flight_log  # noqa: E402


def run(cmd: list[str]) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, check=False, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t


def one(preset: str, out: Path) -> None:
    plan_s = run([sys.executable, "-m", "gcs.cli", "plan", "--preset", preset, "-o", str(out), "--no-plot"])
    replay_s = run([sys.executable, "-m", "gcs.cli", "replay", str(out), "--leg-model", "arducopter", "--no-plot"])
    plan = Plan.load(out / "plan.json")
    rep = json.loads((out / "replay.json").read_text())
    home = plan.scenario.area.home
    frame = GeoFrame(lat0_deg=home.lat_deg, lon0_deg=home.lon_deg)
    print(f"\n## preset {preset}: plan {plan_s:.1f} s, replay {replay_s:.1f} s wall")
    print(f"planned mission time {plan.slots * plan.slot_s:g} s; POP holds {plan.summary.get('pop_hold_s', 0):g} s; "
          f"min data {plan.summary['min_data_bits'] / 1e6:.2f} Mbit; mean CRLB {plan.summary.get('mean_crlb_m2', float('nan')):.3f} m^2")
    print("| UAV | waypoints | flown time (s) | late at landing (s) | largest POP error (s) |")
    print("| --- | --- | --- | --- | --- |")
    radius = Options().match_radius_m
    for u, info in zip(plan.uavs, rep["uavs"]):
        log = read_flight_log(out / "replay" / info["flight_log"])
        f = flown_from_log(log, uav_id=u.id, frame=frame)
        n_wp = sum(1 for it in f.mission if it.command in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME) and it.seq > 0)
        errs = [presence_error_s(f, s.pop.positions_m[u.id - 1], s.pop.t_s, radius) for s in plan.sensors if s.pop is not None]
        worst = max((abs(e) for e in errs if e is not None), default=float("nan"))
        never = sum(e is None for e in errs)
        end = f.end_s
        late = "never" if end is None else f"{end - plan.slots * plan.slot_s:+.2f}"
        print(f"| {u.id} | {n_wp} | {'-' if end is None else f'{end:.2f}'} | {late} | {worst:.2f}{f' ({never} never)' if never else ''} |")
    bad = [f"{c['name']} {c['subject']} ({c['value'] if c['value'] is None else round(c['value'], 3)} vs {c['limit']:g})" for c in rep["checks"] if not c["pass"]]
    print(f"replay: {'every check passes' if not bad else 'fails ' + '; '.join(bad)}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", default="arducopter,paper")
    parser.add_argument("--keep", type=Path, help="write the plans and replays here (default: a temporary folder)")
    parser.add_argument("--no-calibration", action="store_true")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        base = args.keep or Path(tmp)
        for preset in args.presets.split(","):
            one(preset, base / preset)
    if not args.no_calibration:
        print()
        subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_calibration.py")], check=False)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
