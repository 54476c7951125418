"""Diffusion building blocks: the noise schedule and one sampler per module."""
