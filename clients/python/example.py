"""Example: a reach onto a table, end to end, with the Python client.

    .venv/bin/python clients/python/example.py --url http://127.0.0.1:8000 --out artifacts/example

Uses a sample scene by name (`--scene`, default the wooden table) or a mesh file (`--mesh`),
follows the job's progress, prints the metrics and writes motion.json / .bvh / .glb.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from goalmotion_client import ApiError, GoalMotionClient, JobFailed


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--url", default="http://127.0.0.1:8000")
    ap.add_argument("--scene", default="polyhaven_wooden_table_02", help="sample scene name")
    ap.add_argument("--mesh", type=Path, help="upload this mesh instead of a sample scene")
    ap.add_argument("--start", type=float, nargs=2, default=(0.0, 0.9), metavar=("X", "Z"))
    ap.add_argument("--facing", type=float, default=180.0, help="degrees, 0 faces +Z")
    ap.add_argument(
        "--goal",
        type=float,
        nargs=3,
        default=(0.15, 0.82, 0.1),
        metavar=("X", "Y", "Z"),
        help="right-wrist goal (m)",
    )
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("artifacts/example"))
    args = ap.parse_args(argv)

    with GoalMotionClient(args.url) as gm:
        try:
            scene = gm.upload_scene(args.mesh) if args.mesh else gm.use_sample_scene(args.scene)
            print(f"scene {scene.id[:12]} ready: {scene.triangles} triangles", file=sys.stderr)
            job = gm.submit(
                scene.id,
                "reach",
                start=([args.start[0], 0.0, args.start[1]], args.facing),
                goals=[("right_wrist", args.goal)],
                seconds=args.seconds,
                seed=args.seed,
            )

            def show(event) -> None:
                if event.event == "progress":
                    d = event.data
                    print(
                        f"\r{d['stage']:>7} {d['step']:>3}/{d['total']:<3} "
                        f"{100 * d['fraction']:5.1f}%",
                        end="",
                        file=sys.stderr,
                    )
                elif event.event == "preview":
                    print(
                        "\n  stage-1 key joints:",
                        ", ".join(event.data["key_joints"]),
                        file=sys.stderr,
                    )

            job = gm.wait(job.id, on_event=show)
            print(file=sys.stderr)
        except ApiError as e:
            print(
                f"error: {e.detail}" + (f" (field {e.field})" if e.field else ""), file=sys.stderr
            )
            return 1
        except JobFailed as e:
            print(f"error: {e}", file=sys.stderr)
            return 1
        args.out.mkdir(parents=True, exist_ok=True)
        for fmt in ("json", "bvh", "glb"):
            path = gm.download(job.id, fmt, args.out / f"motion.{fmt}")
            print(f"wrote {path} ({path.stat().st_size:,} bytes)", file=sys.stderr)
        for k, v in (job.metrics or {}).items():
            print(f"{k:>22}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
