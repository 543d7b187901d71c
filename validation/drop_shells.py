"""Does a run's class hinge on one shell?  Drop the fitted shells one at a time on real runs.

Every run of the seed-scatter sweep is profiled with the error model (with
and without the wall exclusion) and fitted with the GLS fit; then each fitted
shell in turn is removed (its mean set to NaN, so the fit drops its row and
column of the covariance) and the run refitted.  Counted: the runs whose class
changes when some single shell is dropped, per dropped shell, and the classes
of the full fits.

Run (writes validation/results/drop_shells.json):

    .venv/bin/python validation/drop_shells.py --runs RUNS_DIR
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import sys
from pathlib import Path

import numpy as np

from kappamap.dump import read_dump
from kappamap.fit import fit_dataset
from kappamap.profile import profile_from_radial, radial_displacement
from kappamap.shellnoise import ERROR_MODEL

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import command_line, git_commit, write_results  # noqa: E402

HERE = Path(__file__).resolve().parent




def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=Path, required=True)
    ap.add_argument("--out", type=Path, default=HERE / "results" / "drop_shells.json")
    ap.add_argument("--wall-exclusion", type=float, nargs="+", default=[0.0, 1.4])
    args = ap.parse_args(argv)
    run_dirs = sorted(p.parent for p in args.runs.glob(
        "protocol~*/n_atoms~*/k_n~*/phi~*/drag_ratio~*/seed~*/inflation~*/run.json")
        if (p.parent / "state.dump").exists())
    out: dict = {"command": command_line(__file__, argv), "commit": git_commit(),
                 "error_model": ERROR_MODEL, "runs": len(run_dirs), "by_wall_exclusion": {}}
    cache = []
    for run_dir in run_dirs:
        record = json.loads((run_dir / "run.json").read_text())
        rd = radial_displacement(read_dump(run_dir.parent / "pack" / "state.dump"), read_dump(run_dir / "state.dump"))
        cache.append((run_dir, record, rd))
    for wx in args.wall_exclusion:
        classes = collections.Counter()
        changed_runs = 0
        flips_by_shell = collections.Counter()
        flips: list[dict] = []
        dbic_spread = []
        for run_dir, record, rd in cache:
            r_out = float(record["derived"]["r_out"])
            ds = profile_from_radial(rd, r_out, slab_half_width=None, wall_exclusion=wx)
            full = fit_dataset(ds)
            classes[full.response] += 1
            used = [float(r) for r in full.r_used]
            rm = ds["r_mean"].to_numpy()
            changed = False
            dbics = []
            for r_drop in used:
                k = int(np.nanargmin(np.abs(rm - r_drop)))
                d = ds.copy(deep=True)
                d["d_r"].values[k] = np.nan
                fr = fit_dataset(d)
                dbics.append(fr.delta_bic)
                if fr.response != full.response:
                    changed = True
                    flips_by_shell[f"{ds['r_lo'].values[k]:g}-{ds['r_hi'].values[k]:g}"] += 1
                    flips.append({"run": str(run_dir.relative_to(args.runs)), "dropped_shell_r_mean": r_drop,
                                  "full": full.response, "dropped": fr.response,
                                  "delta_bic_full": full.delta_bic, "delta_bic_dropped": fr.delta_bic})
            changed_runs += changed
            if dbics:
                dbic_spread.append(float(np.nanmax(dbics) - np.nanmin(dbics)))
        entry = {"classes_full_fit": dict(classes), "runs_whose_class_changes_on_dropping_one_shell": changed_runs,
                 "class_changes_by_dropped_shell_lj_length": dict(flips_by_shell),
                 "median_delta_bic_range_over_drops": float(np.median(dbic_spread)) if dbic_spread else math.nan,
                 "changes": flips}
        out["by_wall_exclusion"][f"{wx:g}"] = entry
        print(f"wall exclusion {wx:g} lj length: classes {dict(classes)}; {changed_runs} of {len(cache)} runs "
              f"change class when one shell is dropped; by shell {dict(flips_by_shell)}; median "
              f"delta_bic range {entry['median_delta_bic_range_over_drops']:.2f}")


    write_results(args.out, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
