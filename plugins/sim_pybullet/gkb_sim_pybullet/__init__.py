"""gkb's pybullet backend: a plugin distribution (``gkb-sim-pybullet``).

The plugin module (:mod:`gkb_sim_pybullet.plugin`) imports without pybullet; the engine is
imported only when the backend is loaded (:mod:`gkb_sim_pybullet.backend`).
"""

__version__ = "0.1.0"
