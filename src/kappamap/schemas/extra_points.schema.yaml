$schema: "https://json-schema.org/draft/2020-12/schema"
description: >
  One row of the `extra_points` TSV: one extra run. Columns and ranges are those
  of the `sweep` lists in config.schema.yaml (tests/test_config.py keeps them equal).
type: object
additionalProperties: false
required: [n_atoms, k_n, phi, drag_ratio, seed, inflation]
properties:
  n_atoms:
    description: Number of spheres, the fixed centre sphere included.
    unit: dimensionless
    type: integer
    minimum: 100
    maximum: 10000000
  k_n:
    description: Hertz contact stiffness K_n (pairs and wall).
    unit: "lj pressure"
    type: number
    exclusiveMinimum: 0
  phi:
    description: Target packing fraction.
    unit: dimensionless
    type: number
    exclusiveMinimum: 0
    maximum: 0.74
  drag_ratio:
    description: Drag damping ratio zeta_drag = gamma_drag / (2 sqrt(m k_n)).
    unit: dimensionless
    type: number
    minimum: 0
    maximum: 10
  seed:
    description: Seed of the random starting configuration (an integer).
    unit: dimensionless
    type: integer
    minimum: 1
    maximum: 899999999
  inflation:
    description: Growth of the centre sphere's radius.
    unit: percent
    type: number
    exclusiveMinimum: 0
    exclusiveMaximum: 100
