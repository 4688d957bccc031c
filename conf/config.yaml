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
  # gkb --help: gkb's tasks and usage, then the config groups Hydra lists
  help:
    app_name: gkb
    template: |-
      gkb: grasp planning with a grasping knowledge base that learns; headless, on MuJoCo,
      pybullet and DART (the backends are plugins; gkb task=info lists them).

      Usage: gkb [task=TASK] [+sim=BACKEND [sim.KEY=VALUE ...]] [KEY=VALUE ...]
             gkb -m +sim=mujoco,pybullet,dart task=validate    (-m sweeps: one job a value)

      Tasks (task=NAME):
        main      the paper's experiments end to end (the default): train, grasp novel objects, report
        train     train the training set into the store (store.path)
        grasp     grasp an object (object.mesh=PATH ...) with the store's knowledge; grasp.learn=true learns
        execute   execute and hold-test one grasp of the object
        validate  the same grasp set in one backend; a sweep over backends writes crossval.md/json
        crossval  every installed backend in one process, the same report
        show      print the store as the paper's tables
        export    write the store to path=FILE (JSON); import reads one in
        info      the installed backends, hands, materials, objects and CoACD's settings

      gkb --cfg job prints a run's whole config; any of its keys can be given as KEY=VALUE.
      Errors are one line with exit code 2; hydra.verbose=true shows the traceback.

      == Config groups ==
      $APP_CONFIG_GROUPS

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
