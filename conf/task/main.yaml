# The main job (plain `gkb`, or `gkb +sim=NAME`): the paper's experiments end to end.
# 1. train the paper's training set (conf/train/paper.yaml) into store.path unless the store has it;
# 2. for each training object, the time to its first good grasp from scratch (Algorithm 1's order);
# 3. grasp each novel object (conf/novel/paper.yaml) with the knowledge base, learning on,
#    and the same object from scratch, to compare the grasp evaluations;
# 4. both obstacle scenes (the phone and the mug beside a cube; conf/novel/paper.yaml);
# 5. the tables (terminal, report.md, report.json) and a picture of each chosen grasp.
name: main
# where the learning goes: run (a copy of the store in the run directory: every run starts
# from the trained base and the grown base is kept with the run) | store (store.path itself)
learn_into: run
# true: the base is store.path with the backend's name before its suffix (gkb.mujoco.sqlite),
# so the jobs of a sweep over backends each train and keep their own
store_per_sim: true
# conf/novel/NAME.yaml, or a path to such a file (relative to where gkb is started). Its
# entries are training entries: mesh (shape mesh implied; relative to the file) or a
# primitive, material, weight (kg). The whole set (and its scenes) is built and checked,
# the hand able to grasp every object, before anything is trained or grasped.
novel: paper
from_scratch: true   # also search each novel object from scratch (the evaluations compared)
pictures: true
