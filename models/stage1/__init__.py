"""Stage 1 (paper 3.1): key-joint trajectory diffusion with guidance and the suggestive-path
ControlNet branch."""
