"""Physics backends realising the task spec, behind one protocol (base.py) and a registry.

MuJoCo picks its GL platform when first imported; on a headless machine GLFW fails. EGL is
the default here (any import of ``backends`` sets it before a backend imports mujoco); a
user's own MUJOCO_GL wins.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
