# gkb's primary config. Choose a backend with +sim=NAME (gkb +sim=pybullet) and sweep
# backends with -m (gkb -m +sim=pybullet,mujoco). Without +sim, `default_sim` runs with
# its default options. `gkb task=info` lists the installed backends.
defaults:
  - gkb_schema
  - hand: barrett
  - object: box
  - hold: default
  - task: execute
  - _self_

default_sim: pybullet
seed: 0
# where CoACD's convex pieces are cached (null: $GKB_CACHE_DIR or ~/.cache/gkb/coacd)
cache_dir: null

hydra:
  callbacks:
    crossval:
      _target_: gkb.callbacks.CrossvalCallback
