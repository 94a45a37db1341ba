"""Buildings: occupancy maps, procedural plans, ROS map and mesh import, 3D scenes, the camera.

Import the submodules directly (e.g. `pipelines.world.buildings`); this package imports nothing so
that light users do not pay for trimesh or pyrender.
"""
