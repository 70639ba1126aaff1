"""`vista-export`: turn the official STA checkpoint into verified ONNX graphs.

Parsing imports nothing heavy; torch and onnx load only once the arguments are valid.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from pathlib import Path

from vista_edge.contract import PRECISIONS, ROLES
from vista_edge.entry import run_entry_point
from vista_edge.errors import ConfigError
from vista_edge.progress import StepBar
from vista_edge.stop import stop_signals
from vista_edge.versions import add_version_argument, runtime_lines

PROGRAM = "vista-export"
DESCRIPTION = """\
Export the ViSTA-SLAM STA frontend checkpoint (frontend_sta_weights.pth) to three ONNX
graphs (encoder, decoder + pose head, point head) plus manifest.json, verify them against
the PyTorch network on bundled sample images, and write them only if they pass.
"""
EPILOG = """\
examples:
  vista-export frontend_sta_weights.pth -o model_fp32
  vista-export frontend_sta_weights.pth -o model_int8 --precision int8     # CPU robots
  vista-export frontend_sta_weights.pth -o model_fp16 --precision fp16     # GPU robots
  vista-export --tiny -o models/tiny --overwrite                          # tiny seeded test model
  vista-export ckpt.pth -o model_int8 --precision int8 --calibration-images frames/   # int8 fitted to your camera

An existing export in the -o folder is replaced only with --overwrite, and only once the new
export is complete and verified.

The model size is inferred from the checkpoint's tensor shapes; --override KEY=VALUE
(e.g. dec_depth=12) changes it, and the checkpoint must then match it exactly.
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROGRAM, description=DESCRIPTION, epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "checkpoint",
        nargs="?",
        type=Path,
        metavar="CHECKPOINT",
        help="official checkpoint (.pth/.pt, {'model': sd} or a bare state dict)",
    )
    parser.add_argument("-o", "--output", type=Path, help="export folder (default: vista-model-PRECISION)")
    parser.add_argument(
        "--precision", choices=PRECISIONS, default="fp32", help="fp32 (default), fp16 (GPU) or int8 (CPU)"
    )
    parser.add_argument(
        "--calibration-images",
        type=Path,
        metavar="DIR|VIDEO",
        help="int8 only: calibrate on your own frames (a folder of images or a video; up to 32 evenly spaced "
        "frames, consecutive ones paired) and report int8's error on them",
    )
    parser.add_argument(
        "--verify",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="compare onnxruntime with PyTorch (default on)",
    )
    parser.add_argument(
        "--force", action="store_true", help="write the graphs even if verification misses its tolerance"
    )
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an earlier export in the folder (once the new one is complete)",
    )
    parser.add_argument("--tiny", action="store_true", help="export the tiny seeded model instead of a checkpoint")
    parser.add_argument("--seed", type=int, default=None, help="seed of the --tiny weights (default 0)")
    parser.add_argument(
        "--override",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override an inferred config value (repeatable)",
    )
    parser.add_argument(
        "--trust-pickle", action="store_true", help="allow arbitrary pickled objects (only for files you trust)"
    )
    parser.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="a bar of the export's stages on stderr (default: only on a terminal; off one, plain lines)",
    )
    add_version_argument(parser, export_versions)
    return parser


def export_versions() -> list[str]:
    """`vista-export --version`: ours, torch and onnx (the exporter), onnxruntime (quantisation, verification)."""
    first, *rest = runtime_lines(PROGRAM)
    return [first, *(_library_line(name) for name in ("torch", "onnx")), *rest]


def _library_line(name: str) -> str:
    try:
        return f"{name} {importlib.import_module(name).__version__}"
    except ImportError:
        return f"{name}: not installed (pip install -e '.[export,cpu]')"


def parse_overrides(items: Sequence[str]) -> dict[str, object]:
    """KEY=VALUE pairs; integer values, `layer_dims` as a comma-separated list."""
    overrides: dict[str, object] = {}
    for item in items:
        key, sep, value = item.partition("=")
        try:
            if not sep:
                raise ValueError
            overrides[key] = tuple(int(v) for v in value.split(",")) if key == "layer_dims" else int(value)
        except ValueError:
            raise ConfigError(f"--override {item!r} must be KEY=INTEGER (layer_dims=A,B,C,D)") from None
    return overrides


def run(args: argparse.Namespace) -> int:
    from export.checkpoint import build_model, load_checkpoint
    from export.pipeline import ExportRequest, check_export_folder, export_model, stage
    from export.tiny import DEFAULT_SEED, state_digest, tiny_state_dict

    output = args.output or Path(f"vista-model-{args.precision}")
    overrides = parse_overrides(args.override)
    if args.calibration_images is not None and args.precision != "int8":
        raise ConfigError(f"--calibration-images applies to --precision int8 only (not {args.precision})")
    claimed = check_export_folder(output, args.overwrite)  # before the checkpoint loads: a refusal costs nothing
    progress = StepBar(export_steps(args), PROGRAM, enabled=args.progress)
    try:
        pairs: tuple = ()
        if args.calibration_images is not None:
            from export.precision import calibration_views, view_pairs

            with stage(progress, "read calibration frames"):
                pairs = tuple(view_pairs(calibration_views(args.calibration_images)))
            progress(f"  {len(pairs) + 1} frames of {args.calibration_images}, {len(pairs)} pairs")
        request = ExportRequest(output, args.precision, args.verify, args.force, args.overwrite, pairs)
        with stage(progress, "load checkpoint" if not args.tiny else "generate tiny weights"):
            if args.tiny:
                state = tiny_state_dict(DEFAULT_SEED if args.seed is None else args.seed)
                model, _ = build_model(state, overrides, "tiny model")
                checkpoint_sha256 = state_digest(state)
            else:
                loaded = load_checkpoint(args.checkpoint, overrides, trust_pickle=args.trust_pickle)
                model, checkpoint_sha256 = loaded.model, loaded.sha256
        result = export_model(model, checkpoint_sha256, request, progress, claimed)
    finally:
        progress.close()
        claimed[0].release()
    if not args.verify:
        print("  not verified against PyTorch (--no-verify)")
    print(f"wrote {result.output_dir}/ ({args.precision}); use it with OnnxFrontend('{result.output_dir}')")
    return 0


def export_steps(args: argparse.Namespace) -> int:
    """The stages `run` will go through: calibration frames, load, one per graph, verification(s), write."""
    calibrated = args.calibration_images is not None
    return calibrated + 1 + len(ROLES) + args.verify * (1 + calibrated) + 1


def _main(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.tiny == (args.checkpoint is not None):
        parser.error("give a CHECKPOINT or --tiny (exactly one)")
    if args.seed is not None and not args.tiny:
        parser.error("--seed only applies to --tiny")
    with stop_signals().raising():  # a stop removes the staging folder on its way out (exit 128 + signal)
        return run(args)


def main(argv: Sequence[str] | None = None) -> int:
    return run_entry_point(PROGRAM, _main, argv)


if __name__ == "__main__":
    sys.exit(main())
