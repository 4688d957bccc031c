# gkb's primary config. Choose a backend with +sim=NAME (gkb +sim=pybullet) and sweep
# backends with -m (gkb -m +sim=pybullet,mujoco). Without +sim, `default_sim` runs with
# its default options. `gkb task=info` lists the installed backends.
defaults:
  - gkb_schema
  - hand: barrett
  - object: box
  - hold: default
  - search: default
  - train: paper
  - grasp: default
  - task: main
  - _self_

default_sim: mujoco   # the fastest and most consistent on meshes (benchmarks/README.md)
seed: 0
# where CoACD's convex pieces are cached (null: $GKB_CACHE_DIR or ~/.cache/gkb/coacd)
cache_dir: null
# CoACD runs in a child process under these limits; a mesh that exceeds them is an error
# (null: $GKB_COACD_MEMORY / $GKB_COACD_TIMEOUT, else 4 GiB and 600 s)
decompose:
  memory_gib: null
  timeout_s: null

# The grasping knowledge base: one SQLite file (gkb/store.py). A relative path is taken from
# the directory gkb is started in (not Hydra's run directory), so runs and the jobs of a
# sweep all train into one store: gkb task=train store.path=/data/kb.sqlite
store:
  path: gkb.sqlite
  timeout: 60.0      # s a write waits for another process's write (a sweep's jobs queue)

# The JSON file of `gkb task=export path=FILE` and `gkb task=import path=FILE`
path: null

hydra:
  # Hydra's directories to the microsecond: two runs started in the same second (two
  # backends side by side) must not share a directory
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}
  callbacks:
    crossval:
      _target_: gkb.callbacks.CrossvalCallback
    launcher:  # a joblib sweep's workers start while Hydra prepares the jobs
      _target_: gkb.callbacks.LauncherCallback
