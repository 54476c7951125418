"""What a caller may see and change: the owners of scenes and jobs.

- A job belongs to the key that submitted it (`owner` in its record); any other key gets 404.
- A scene is content-addressed, so two keys that upload the same geometry get the same scene
  id; its `owners` set holds every key that uploaded it. Deleting it drops the caller's claim,
  and the scene itself goes when no owner is left.
- Sample scenes are `shared`: every key reads them and none may delete them. A scene in the
  cache without a record (`goalmotion scene ingest`) has no owners until a key uploads it.
- With no keys configured everyone is `anonymous` and sees everything.
"""

from __future__ import annotations

from typing import Any

from service.context import ServiceContext


def open_mode(ctx: ServiceContext) -> bool:
    return not ctx.auth.enabled


def is_shared(rec: dict[str, Any]) -> bool:
    return rec.get("shared") == "1"


async def may_read_scene(ctx: ServiceContext, scene_id: str, rec: dict, owner: str) -> bool:
    if open_mode(ctx) or is_shared(rec):
        return True
    return bool(await ctx.aredis.sismember(ctx.keys.scene_owners(scene_id), owner))


async def claim_scene(ctx: ServiceContext, scene_id: str, owner: str) -> bool:
    """Add `owner` to the scene's owners and its listing; True if it was not one before."""
    async with ctx.aredis.pipeline(transaction=True) as p:
        p.sadd(ctx.keys.scene_owners(scene_id), owner)
        p.sadd(ctx.keys.owner_scenes(owner), scene_id)
        added, _ = await p.execute()
    return bool(added)


async def release_scene(ctx: ServiceContext, scene_id: str, owner: str) -> int:
    """Drop `owner`'s claim; the number of owners left (0 in the open mode: delete it)."""
    async with ctx.aredis.pipeline(transaction=True) as p:
        p.srem(ctx.keys.scene_owners(scene_id), owner)
        p.srem(ctx.keys.owner_scenes(owner), scene_id)
        p.scard(ctx.keys.scene_owners(scene_id))
        _, _, left = await p.execute()
    return 0 if open_mode(ctx) else int(left)


def may_read_job(ctx: ServiceContext, rec: dict, owner: str) -> bool:
    return open_mode(ctx) or rec.get("owner", "") == owner
