# Conda environment of every rule (used with `snakemake --sdm conda`, e.g. on a cluster).
# Same packages and bounds as pyproject.toml (tests/test_envs.py checks it).
# LAMMPS comes from PyPI (`lammps[mpi]`, with MPICH) exactly as in the pip set-up;
# kappamap itself is installed from this checkout.
name: kappamap
channels:
  - conda-forge
  - nodefaults
dependencies:
  - python>=3.11,<3.14
  - pip
  - numpy>=2.0,<3
  - scipy>=1.13,<2
  - pandas>=2.2,<4
  - xarray>=2025.1,<2027
  - netcdf4>=1.7,<2
  - matplotlib>=3.9,<4
  - jsonschema>=4.18,<5
  - pyyaml>=6.0,<7
  - snakemake>=9.20,<10
  - pip:
      - lammps[mpi]>=2025.7.22,<2026
      - -e ..
