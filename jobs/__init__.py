"""What the API (`service/`) and the workers (`worker/`) share, and nothing else: the settings
both read, the Redis data layout (`state`), the job records and their progress (`records`),
problem JSON (`problems`), staged scenes (`scenes`) and the per-process pipeline and scene cache
(`runtime`).

Imports point one way: `service -> jobs <- worker`, all three over `models`; `jobs` imports
neither side, `worker` never imports `service`, and `service` imports `worker` in one place only
(the embedded backend's worker threads, `service.backend.EmbeddedBackend.start`).
"""
