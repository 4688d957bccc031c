# The Barrett BH8-280 (gkb/hands/barrett.py; URDF and MJCF in assets/hands/barrett/)
name: barrett
