# python -m data_pipelines.parameterize mesh=<.obj/.ply> out=<dir> [labels=<.npy>] [map_method=auto|choi|cmcf]
# Writes <out>/sphere.npz and <out>/quality.json; never writes Hydra's outputs/, .hydra/ or logs.
defaults:
  - _self_
  - override hydra/job_logging: disabled
  - override hydra/hydra_logging: disabled

mesh: null          # template mesh (.obj/.ply/.off/.stl), read without any processing
out: null           # output directory (must not exist, or be empty)
labels: null        # optional (V,) integer .npy of per-vertex part labels
part_names: null    # optional list of names indexed by part id
map_method: auto    # auto | choi | cmcf (spherical.spherical_map); not `method`: conf/method/ is a group
compare_below: 2000 # auto: also run cMCF on parts with at most this many closed-part vertices

hydra:
  output_subdir: null
  run:
    dir: .
  job:
    chdir: false
