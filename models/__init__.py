"""The motion system: skeleton, kinematics, data, scenes, diffusion models and the pipeline.

The library layer: it imports nothing from cli/, bench/, service/, worker/ or jobs/
(tests/test_layering.py). `models.request` and `models.tasks` import without torch, so a
process that only validates requests need not load it.
"""
