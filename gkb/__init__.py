"""gkb: grasp planning with a grasping knowledge base, headless, on several physics engines."""

__version__ = "0.1.0"
