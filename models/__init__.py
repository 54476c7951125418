"""The motion system: skeleton, kinematics, data, scenes, diffusion models and the pipeline.

Importable without the service (the service never imports torch).
"""
