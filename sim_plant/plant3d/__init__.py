"""A 3-D plant for the real flight stack: two quadrotors (PX4's 10016 Iris), two unilateral cables and a rigid
payload, integrated by MuJoCo (docs/plant3d.md). ``iris`` is the airframe, ``model`` the MJCF it becomes,
``world`` the stepping world with its truth signals."""
