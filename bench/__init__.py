"""Benchmarks (pipeline, stage1, stage2, scene, service) and their figures; the
`goalmotion bench` and `goalmotion scene bench` commands (cli/) call them."""
