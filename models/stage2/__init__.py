"""Stage 2 (paper 3.2): full-body motion diffusion conditioned frame-wise on key joints."""
