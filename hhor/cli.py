"""Command line: ``hhor <stage> ...`` runs one stage outside Snakemake (same functions, same config)."""

from __future__ import annotations

import argparse
import json
import sys

from hhor.config import ConfigError, load_config, stage_config


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="hhor", description=__doc__)
    parser.add_argument("--config", default="config/config.yaml", help="pipeline config file (default: %(default)s)")
    sub = parser.add_subparsers(dest="command", required=True)
    syn = sub.add_parser("synthesize", help="render a synthetic capture")
    syn.add_argument("source", help="procedural:<recipe> or a mesh file")
    syn.add_argument("out_dir")
    frames = sub.add_parser("extract-frames", help="video -> frames")
    frames.add_argument("capture_dir")
    frames.add_argument("out_dir")
    hand = sub.add_parser("build-hand", help="write the open hand model in MANO .pkl layout")
    hand.add_argument("out_pkl")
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

            save_mano_pkl(load_hand_model(None, stage_config(config, "hand").side), args.out_pkl)
    except (ConfigError, FileNotFoundError, ValueError) as err:
        print(f"hhor: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
