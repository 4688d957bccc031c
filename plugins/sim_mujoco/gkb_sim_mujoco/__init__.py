"""gkb's MuJoCo backend, a plugin registered through the ``gkb.backends`` entry point.

Importing this package does not import MuJoCo: :mod:`gkb_sim_mujoco.plugin` declares the
backend and :mod:`gkb_sim_mujoco.backend` (which needs ``mujoco``) is imported only when the
backend is first used.
"""

__version__ = "0.1.0"
