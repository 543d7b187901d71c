"""Write reference_fits.json: the physical-mode fits of the real profiles in this folder.

Run with the kappamap version whose fits are the reference (the file records its
commit), from the repository root:

    PYTHONPATH=<that version's src> .venv/bin/python tests/data/real_profiles/make_reference.py COMMIT

The profiles are three seeds of one N = 4000 point (k_n = 2000 lj pressure,
phi = 0.65, inflation 30 %, damped MD) of the seed-scatter sweep
(docs/results/seed-scatter-n4000), with their shell covariances.
tests/test_fit_floating.py checks that the physical fit mode still gives these fits.
"""

import json
import math
import sys
from pathlib import Path

import xarray as xr

from kappamap.fit import fit_dataset, fit_joint, profile_input

HERE = Path(__file__).parent


def clean(d):
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


def main(commit: str) -> None:
    paths = sorted(HERE.glob("*.nc"))
    datasets = [xr.load_dataset(p) for p in paths]
    single = {p.name: clean(fit_dataset(ds).to_dict()) for p, ds in zip(paths, datasets)}
    inputs = [profile_input(ds)[0] for ds in datasets]
    joint = fit_joint(inputs, float(datasets[0].attrs["r_out"]), float(datasets[0].attrs["r_in"]))
    out = {"commit": commit, "single": single, "joint": clean(joint.to_dict()),
           "joint_files": [p.name for p in paths]}
    (HERE / "reference_fits.json").write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main(sys.argv[1])
