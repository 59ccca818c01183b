"""Command line: ``hhor <stage> ...`` runs one stage outside Snakemake (same functions, same config)."""

from __future__ import annotations

import argparse
import json
import sys

from hhor import __version__
from hhor.config import ConfigError, load_config, stage_config


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="hhor", description=__doc__)
    parser.add_argument("--config", default="config/config.yaml", help="pipeline config file (default: %(default)s)")
    parser.add_argument("--version", action="version", version=f"hhor {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    syn = sub.add_parser("synthesize", help="render a synthetic capture")
    syn.add_argument("source", help="scan:<name> (a packaged real scan, e.g. scan:ycb_017_orange), procedural:<recipe> or a mesh file")
    syn.add_argument("out_dir")
    frames = sub.add_parser("extract-frames", help="video -> frames")
    frames.add_argument("capture_dir")
    frames.add_argument("out_dir")
    hand = sub.add_parser("build-hand", help="write the open hand model in MANO .pkl layout")
    hand.add_argument("out_pkl")
    split = sub.add_parser("split-mesh", help="labelled hand+object mesh -> object mesh")
    split.add_argument("in_ply")
    split.add_argument("out_ply")
    split.add_argument("--preview", help="preview JPEG (default: next to out_ply)")
    fill = sub.add_parser("fill-mesh", help="object mesh -> watertight hole-filled mesh (post.fill_method: faired patches or screened Poisson)")
    fill.add_argument("in_ply")
    fill.add_argument("out_ply")
    fill.add_argument("--preview", help="preview JPEG (default: next to out_ply)")
    ev = sub.add_parser("evaluate", help="score an object mesh against a GT mesh -> metrics JSON")
    ev.add_argument("mesh")
    ev.add_argument("out_json")
    ev.add_argument("--gt", help="ground-truth mesh (.ply/.obj/.glb); omitted: geometry metrics are null")
    ev.add_argument("--neus-metrics", help="NeuS metrics.json to copy the held-out PSNR from")
    ev.add_argument("--canonical", action="store_true", help="the GT is in the hand-canonical frame: also score without ICP")
    ev.add_argument("--preview", help="preview JPEG (default: next to out_json)")
    args = parser.parse_args(argv)
    try:
        config = load_config(args.config)
        if args.command == "synthesize":
            from hhor.capture.synthesize import synthesize_capture

            info = synthesize_capture(args.source, args.out_dir, stage_config(config, "synthesize"), stage_config(config, "hand"))
            print(json.dumps(info, indent=1))
        elif args.command == "extract-frames":
            from hhor.frames import extract_frames

            meta = extract_frames(args.capture_dir, args.out_dir, stage_config(config, "frames"))
            print(f"{len(meta['source_indices'])} frames written to {args.out_dir}")
        elif args.command == "build-hand":
            from hhor.hand.model import load_hand_model, save_mano_pkl

            save_mano_pkl(load_hand_model(None, stage_config(config, "hand").render_side), args.out_pkl)
        elif args.command in ("split-mesh", "fill-mesh"):
            from pathlib import Path

            from hhor.post import fill_mesh, split_mesh

            run = split_mesh if args.command == "split-mesh" else fill_mesh
            info = run(args.in_ply, args.out_ply, args.preview or Path(args.out_ply).with_suffix(".jpg"), stage_config(config, "post"))
            print(json.dumps(info, indent=1))
        elif args.command == "evaluate":
            from pathlib import Path

            from hhor.eval.evaluate import evaluate_object

            result = evaluate_object(args.mesh, args.gt, args.neus_metrics, args.out_json, args.preview or Path(args.out_json).with_suffix(".jpg"),
                                     stage_config(config, "evaluate"), canonical=args.canonical)
            print(json.dumps({k: v for k, v in result.items() if k != "icp"}, indent=1))
    except (ConfigError, FileNotFoundError, ValueError) as err:
        print(f"hhor: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
