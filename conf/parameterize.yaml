# python -m data_pipelines.parameterize mesh=<.obj/.ply> out=<dir> [labels=<.npy>] [map_method=auto|choi|cmcf|balanced]
# Writes <out>/sphere.npz and <out>/quality.json; never writes Hydra's outputs/, .hydra/ or logs.
defaults:
  - _self_
  - override hydra/job_logging: disabled
  - override hydra/hydra_logging: disabled

mesh: null          # template mesh (.obj/.ply/.off/.stl), read without any processing
out: null           # output directory (must not exist, or be empty)
labels: null        # optional (V,) integer .npy of per-vertex part labels
part_names: null    # optional list of names indexed by part id
# auto | choi | cmcf | balanced (spherical.spherical_map); not `method`: conf/method/ is a group.
# The pipeline sets it from the main config's `sphere_map` (conf/config.yaml).
map_method: auto
compare_below: 2000 # auto: also run cMCF on parts with at most this many closed-part vertices
big_triangles: 6    # Choi big-triangle candidates mapped per part (each costs one Choi map); the best is kept
balanced:           # map_method=balanced: the conformal map, then data_pipelines.balanced.balanced_map
  alpha: 0.5              # weight of the conformal energy against the area energy
  goal_log_area_std: 1.0  # stop once std log(sphere/mesh area) <= this ...
  goal_min_edge: 1.0e-3   # ... and every template edge on the unit sphere >= this
  max_sweeps: 2000        # Gauss-Seidel sweeps; goal not reached by then: a warning naming the part

hydra:
  output_subdir: null
  run:
    dir: .
  job:
    chdir: false
