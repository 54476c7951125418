"""The motion dataset: CMU BVH takes retargeted to our skeleton, windows, split and card."""
