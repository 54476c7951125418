"""Scene package: ingest uploaded meshes, build SDF grids, floors and walkable maps, plan
suggestive paths, compute BPS features, and cache it all by content address.

Entry points: `SceneCache` (cache.py) -> `Scene` (scene.py); tunables in `SceneConfig`
(config.py); errors in errors.py. Importing this package imports nothing heavy (no torch), so
the service can use `ingest` and the errors for upload validation.
"""
