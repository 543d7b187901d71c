$schema: "https://json-schema.org/draft/2020-12/schema"
description: >
  Configuration of the kappamap workflow. All physical quantities are in LAMMPS
  `units lj` (lengths in units where the small spheres have radius 0.5, every
  mass 1). Every key carries a description, its unit and its default.
type: object
additionalProperties: false
properties:
  sweep:
    description: The sweep, a full grid of these lists (plus `extra_points`).
    unit: "-"
    type: object
    additionalProperties: false
    default: {}
    properties:
      n_atoms:
        description: Number of spheres, the fixed centre sphere included (half radius 0.5, half 0.7).
        unit: dimensionless
        type: array
        minItems: 1
        items: {type: integer, minimum: 100, maximum: 10000000}
        default: [2000]
      k_n:
        description: >
          Hertz contact stiffness K_n of gran/hertz/history, pairs and wall (force
          k_n delta sqrt(delta R_eff), so k_n is a pressure and P / k_n is dimensionless).
        unit: lj pressure
        type: array
        minItems: 1
        items: {type: number, exclusiveMinimum: 0}
        default: [2000.0, 200000.0]
      phi:
        description: Target packing fraction (sum of sphere volumes over the wall's volume); sets the wall radius.
        unit: dimensionless
        type: array
        minItems: 1
        items: {type: number, exclusiveMinimum: 0, maximum: 0.74}
        default: [0.62, 0.63, 0.64, 0.66, 0.70]
      inflation:
        description: Growth of the centre sphere's radius.
        unit: percent
        type: array
        minItems: 1
        items: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 100}
        default: [10.0, 30.0]
      drag_ratio:
        description: >
          Drag damping ratio zeta_drag = gamma_drag / (2 sqrt(m k_n)) of a global
          `fix viscous` on the mobile spheres; 0 is the paper's literal protocol (contact damping only).
        unit: dimensionless
        type: array
        minItems: 1
        items: {type: number, minimum: 0, maximum: 10}
        default: [0.0035]
      seeds:
        description: Explicit seeds of the random starting configurations (one packing each).
        unit: dimensionless
        type: array
        items: {type: integer, minimum: 1, maximum: 899999999}
        default: []
      n_seeds:
        description: Number of further seeds derived reproducibly from `master_seed`.
        unit: dimensionless
        type: integer
        minimum: 0
        maximum: 100000
        default: 6
      master_seed:
        description: Master seed from which `n_seeds` seeds are derived.
        unit: dimensionless
        type: integer
        minimum: 0
        default: 2022
      max_runs:
        description: >
          Largest number of runs (grid plus extra points) the workflow accepts; a larger
          sweep is refused before its DAG is built. Snakemake needs about 4 ms and two jobs
          per run to build the DAG, so 20000 runs take minutes before the first job starts.
        unit: dimensionless
        type: integer
        minimum: 1
        default: 20000
  extra_points:
    description: >
      Optional TSV of extra runs for irregular sweeps, one run per row with columns
      n_atoms, k_n, phi, drag_ratio, seed, inflation (units as in `sweep`); '' for none.
      Each row is validated against src/kappamap/schemas/extra_points.schema.yaml.
    unit: "-"
    type: string
    default: ""
  simulation:
    description: Fixed parameters of the LAMMPS protocol (all of them enter the run directory's fingerprint).
    unit: "-"
    type: object
    additionalProperties: false
    default: {}
    properties:
      protocol:
        description: >
          Relaxation protocol of the packing and of every inflation: "fire" (FIRE 2.0
          minimisation of the same Hertz model, docs/relaxation.md) or "damped-md"
          (damped Newtonian dynamics, the paper's literal protocol).
        unit: "-"
        type: string
        enum: [fire, damped-md]
        default: fire
      fire:
        description: Settings of LAMMPS min_style fire (min_modify keywords); used when protocol is fire.
        unit: "-"
        type: object
        additionalProperties: false
        default: {}
        properties:
          timestep_factor:
            description: >
              Initial FIRE time step over sqrt(m / k_n). The static equilibrium does not depend
              on k_n, so scaling the FIRE step with sqrt(m / k_n) makes its path the same at
              every k_n. 0.2236 is the 0.005 lj time measured best at k_n = 2000; at k_n = 2e5 it
              took 5.4x fewer iterations than the MD time step (docs/relaxation.md).
            unit: dimensionless
            type: number
            exclusiveMinimum: 0
            maximum: 2.0
            default: 0.2236
          tmax:
            description: Largest FIRE time step over the initial one (timestep_factor sqrt(m / k_n)); LAMMPS's default 10 stalled here.
            unit: dimensionless
            type: number
            minimum: 1.0
            maximum: 100.0
            default: 4.0
          dmax:
            description: Largest displacement of a sphere in one FIRE iteration.
            unit: lj length
            type: number
            exclusiveMinimum: 0
            maximum: 1.0
            default: 0.1
          delaystep:
            description: FIRE iterations after a restart before the time step may grow.
            unit: iterations
            type: integer
            minimum: 0
            maximum: 100000
            default: 20
          vdfmax:
            description: >
              Consecutive iterations with P(t) < 0 after which LAMMPS stops the
              minimisation; the run then records converged = false with this stop reason.
            unit: iterations
            type: integer
            minimum: 1
            maximum: 1000000000
            default: 1000000
          integrator:
            description: Time integrator of FIRE.
            unit: "-"
            type: string
            enum: [eulerimplicit, verlet, leapfrog, eulerexplicit]
            default: eulerimplicit
          max_iterations:
            description: Iteration limit of each FIRE relaxation (packing and inflation); reaching it gives converged = false. Not part of the protocol fingerprint; raising it reruns only the relaxations that reached the old limit.
            unit: iterations
            type: integer
            minimum: 1
            maximum: 1000000000
            default: 2000000
      gamma_n:
        description: Normal contact damping gamma_n of gran/hertz/history (pairs and wall); the paper uses 500.
        unit: "1 / (lj time lj length)"
        type: number
        minimum: 0
        maximum: 1.0e+6
        default: 500.0
      phi_start:
        description: Packing fraction of the random start, before the wall is shrunk to the target.
        unit: dimensionless
        type: number
        exclusiveMinimum: 0
        maximum: 0.3
        default: 0.25
      compress_time:
        description: Duration of the wall compression from phi_start to phi.
        unit: lj time
        type: number
        exclusiveMinimum: 0
        maximum: 1.0e+6
        default: 20.0
      timestep:
        description: >
          Time step; null applies the rule dt = min(0.85 sqrt(m / k_n), 2.5 m / gamma_n)
          (docs/simulation.md, "Time step").
        unit: lj time
        type: [number, "null"]
        exclusiveMinimum: 0
        maximum: 1.0
        default: null
      force_tolerance:
        description: >
          Convergence when the largest static (elastic) force on a mobile sphere, recomputed
          with the velocities zeroed, is below this (both protocols; damped MD also needs the kinetic energy test).
        unit: lj force
        type: number
        exclusiveMinimum: 0
        maximum: 1.0
        default: 1.0e-7
      ke_tolerance:
        description: Damped-MD convergence also needs the kinetic energy per mobile sphere below this.
        unit: lj energy
        type: number
        exclusiveMinimum: 0
        maximum: 1.0
        default: 1.0e-14
      max_steps_pack:
        description: Step limit of the packing's damped-MD relaxation (after compression); reaching it gives converged = false. Not part of the protocol fingerprint; raising it reruns only the packings that reached the old limit.
        unit: time steps
        type: integer
        minimum: 1
        maximum: 1000000000
        default: 2000000
      max_steps_inflate:
        description: Step limit of the damped-MD relaxation after inflation; reaching it gives converged = false. Not part of the protocol fingerprint; raising it reruns only the inflations that reached the old limit.
        unit: time steps
        type: integer
        minimum: 1
        maximum: 1000000000
        default: 1000000
      check_every:
        description: Steps between two convergence checks of damped MD.
        unit: time steps
        type: integer
        minimum: 1
        maximum: 100000
        default: 100
      health_tolerance:
        description: >
          Largest accepted relative deviation of virial/wall pressure from the
          ratio that force balance implies; a run beyond it is flagged unhealthy.
        unit: dimensionless
        type: number
        exclusiveMinimum: 0
        maximum: 1.0
        default: 0.02
  lammps:
    description: How LAMMPS is started (not physics; changing it reruns nothing).
    unit: "-"
    type: object
    additionalProperties: false
    default: {}
    properties:
      ranks:
        description: MPI ranks per LAMMPS job (1 runs lmp directly).
        unit: dimensionless
        type: integer
        minimum: 1
        maximum: 4096
        default: 1
      mpi:
        description: MPI launcher for ranks > 1; auto uses srun inside a SLURM job, mpirun elsewhere.
        unit: "-"
        type: string
        enum: [auto, mpirun, srun]
        default: auto
      omp_threads:
        description: OpenMP threads per rank with the OPENMP package (-sf omp); 0 = off.
        unit: dimensionless
        type: integer
        minimum: 0
        maximum: 256
        default: 0
  analysis:
    description: Displacement profile and fits.
    unit: "-"
    type: object
    additionalProperties: false
    default: {}
    properties:
      shell_width:
        description: Width of the spherical shells of the profile (default one small-sphere diameter).
        unit: lj length
        type: number
        exclusiveMinimum: 0
        maximum: 100
        default: 1.0
      min_count:
        description: Shells with fewer particles are left out of the fits.
        unit: dimensionless
        type: integer
        minimum: 2
        maximum: 1000000
        default: 10
      r_min:
        description: Inner end of the fitted r-range; null = from the first shell.
        unit: lj length
        type: [number, "null"]
        minimum: 0
        default: null
      r_max:
        description: Outer end of the fitted r-range; null = to the wall.
        unit: lj length
        type: [number, "null"]
        exclusiveMinimum: 0
        default: null
      radii:
        description: >-
          Fit mode of the radii. physical: both models vanish at the wall radius and d0 is taken at the
          inflated sphere's radius. floating: r_out is fitted too (0.9 to 1.1 times the wall radius, one
          parameter more in both models' BIC), and r_in is fitted as the radius where the field reaches
          the imposed displacement of the inflated sphere's surface, as arXiv 2209.05311 let both float
          (see docs/fit.md#floating-radii).
        unit: "-"
        type: string
        enum: [physical, floating]
        default: physical
      wall_exclusion:
        description: >-
          Particles whose centre lies within this distance of the wall (r > r_out - wall_exclusion)
          are left out of the profile and its covariance; the default, one large-sphere diameter,
          removes the layer of spheres that touch the wall (see docs/error-model.md). 0 keeps every particle.
        unit: lj length
        type: number
        minimum: 0
        maximum: 10
        default: 1.4
      d2min_cutoff:
        description: Neighbour cutoff of the non-affine displacement D2min (in the state before inflation).
        unit: lj length
        type: number
        exclusiveMinimum: 0
        maximum: 10
        default: 2.0
  size_scaling:
    description: >
      The size-scaling output (results/size_scaling.nc and its figure, made when the sweep has
      at least 3 sizes N). Read only by the size_scaling rule: changing it reruns that job alone,
      not LAMMPS and not the per-run analysis (docs/size-scaling.md).
    unit: "-"
    type: object
    additionalProperties: false
    default: {}
    properties:
      curves:
        description: >
          What a size curve holds fixed besides k_n, drag_ratio and inflation. fixed-phi: the packing
          fraction (one curve per phi). fixed-pressure: the distance from jamming, with phi changing
          with N (the curve joins the one phi of every size; the sweep must have exactly one phi per
          size of each curve, which is checked before any job starts); size_scaling.nc then has a
          per-size `phi` variable instead of a `phi` dimension, and its `curves` attribute says which.
        unit: "-"
        type: string
        enum: [fixed-phi, fixed-pressure]
        default: fixed-phi
  resources:
    description: Scheduler resources per LAMMPS job (an executor such as SLURM uses them).
    unit: "-"
    type: object
    additionalProperties: false
    default: {}
    properties:
      pack_mem_mb:
        description: Memory of a packing job.
        unit: MB
        type: integer
        minimum: 100
        default: 2000
      pack_runtime:
        description: Wall-time limit of a packing job.
        unit: minutes
        type: integer
        minimum: 1
        default: 120
      inflate_mem_mb:
        description: Memory of an inflation job.
        unit: MB
        type: integer
        minimum: 100
        default: 2000
      inflate_runtime:
        description: Wall-time limit of an inflation job.
        unit: minutes
        type: integer
        minimum: 1
        default: 60
