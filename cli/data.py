"""`goalmotion data build | card`."""

from __future__ import annotations

import json
import sys
from typing import Annotated

import typer

from models.settings import get_settings

app = typer.Typer(no_args_is_help=True, add_completion=False)


@app.command("build")
def build_cmd(
    force: Annotated[bool, typer.Option(help="Rebuild even if the cache is current.")] = False,
    workers: Annotated[int, typer.Option(help="Processes for parsing BVH files.")] = 2,
    as_json: Annotated[bool, typer.Option("--json", help="Print the card as JSON.")] = False,
) -> None:
    """Retarget every CMU take to our skeleton (cached; rebuilt only when inputs change)."""
    from models.data.build import build

    s = get_settings()
    print(f"building the motion dataset from {s.mocap_dir} ...", file=sys.stderr)
    data = build(s.mocap_dir, s.cache_dir, workers=workers, force=force)
    _report(data, as_json)


@app.command("card")
def card_cmd(
    as_json: Annotated[bool, typer.Option("--json", help="Print the card as JSON.")] = False,
) -> None:
    """Print the data card and write the contact-sheet PNG."""
    from models.data.build import build

    s = get_settings()
    data = build(s.mocap_dir, s.cache_dir)
    _report(data, as_json)


def _report(data, as_json: bool) -> None:
    from models.data.card import contact_sheet, data_card

    s = get_settings()
    card = data_card(data)
    card["contact_sheet"] = str(contact_sheet(data, s.artifacts_dir / "data_contact_sheet.png"))
    if as_json:
        print(json.dumps(card))
        return
    print(
        f"{card['clips']} clips, {card['frames']} frames at {card['fps']:g} fps = "
        f"{card['minutes']} min (built in {card['build_seconds']} s)"
    )
    for split, row in card["splits"].items():
        print(
            f"  {split:5s} clips {row['clips']:3d}  windows {row['windows']:5d}  "
            f"subjects {row['subjects']}  {row['categories']}"
        )
    print(f"  categories {card['categories']}")
    print(f"  contact sheet: {card['contact_sheet']}")


@app.command("agreement")
def agreement_cmd(
    as_json: Annotated[bool, typer.Option("--json", help="Print the figures as JSON.")] = False,
) -> None:
    """Compare the 42 takes that exist in both mb/ and daz/ after retargeting."""
    import numpy as np

    from models.data.agreement import compare_files
    from models.data.build import paired_takes
    from models.data.index import read_index

    s = get_settings()
    index = read_index(s.mocap_dir / "cmu-index.csv")
    rows = [compare_files(a, b, index[a.stem]) for a, b in paired_takes(s.mocap_dir)]
    bones = rows[0]["bone_angle_per_bone_deg"]
    summary = {
        "takes": len(rows),
        "position_m": round(float(np.mean([r["position_m"] for r in rows])), 4),
        "pose_m": round(float(np.mean([r["pose_m"] for r in rows])), 4),
        "pose_m_max_take": round(float(max(r["pose_m"] for r in rows)), 4),
        "bone_angle_deg": {
            b: round(float(np.mean([r["bone_angle_per_bone_deg"][b] for r in rows])), 2)
            for b in bones
        },
        "pose_per_joint_m": {
            j: round(float(np.mean([r["pose_per_joint_m"][j] for r in rows])), 4)
            for j in rows[0]["pose_per_joint_m"]
        },
    }
    if as_json:
        print(json.dumps(summary))
    else:
        for k, v in summary.items():
            print(f"{k}: {v}")
