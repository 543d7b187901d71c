"""kappamap: anomalous elasticity and dipole screening in 3D amorphous packings.

The package holds the pure logic of the workflow (geometry of the packing,
reading LAMMPS dumps, displacement profiles, the classical and screened
models, fits and the phase map).  It knows nothing of Snakemake.
All quantities are in LAMMPS ``units lj``: lengths in units of the particle
radius scale (small spheres have radius 0.5), every mass is 1.
"""

__version__ = "0.1.0"
