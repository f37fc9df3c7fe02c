"""optionrl's environments (installed as ``optionrl_envs``): the soft snake, its CPG, its tasks,
and Four Rooms.

On a machine without a display, dm_control's renderer probe tries GLFW first, which warns
"The DISPLAY environment variable is missing" at import although nothing is rendered (and
offscreen rendering goes on with EGL or OSMesa). That one warning is silenced here, before
anything imports dm_control; set ``MUJOCO_GL=egl`` (or ``osmesa``) to choose the backend.
"""

import warnings

warnings.filterwarnings("ignore", message=r".*The DISPLAY environment variable is missing")
