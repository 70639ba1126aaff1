"""`vista-edge vocab build IMAGES... -o vocab.txt`: train a DBoW2-format ORB vocabulary.

ORBvoc.txt is large and not always at hand; a vocabulary trained on a few hundred images of the
robot's own surroundings works for loop closure. Images are preprocessed like SLAM keyframes
(224 crop, grey) so the descriptors match what the loop detector sees.
"""

from __future__ import annotations

import argparse
import glob
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vista_edge.errors import InputError
from vista_edge.program import PROGRAM, command
from vista_edge.versions import add_version_argument, runtime_lines

COMMAND = command("vocab")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=COMMAND, description="Bag-of-words vocabularies for loop closure.")
    add_version_argument(parser, lambda: runtime_lines(PROGRAM))
    commands = parser.add_subparsers(dest="command", required=True)
    build = commands.add_parser("build", help="train a vocabulary from images (DBoW2/DBoW3 text format)")
    build.add_argument("images", nargs="+", type=Path, help="training images (PNG/JPEG), e.g. frames of a recording")
    build.add_argument("-o", "--output", type=Path, required=True, help="vocabulary text file to write")
    build.add_argument("-k", "--branching", type=int, default=10, help="children per node (default 10, as ORBvoc)")
    build.add_argument("-L", "--levels", type=int, default=4, help="tree depth (default 4; ORBvoc uses 6)")
    build.add_argument("--seed", type=int, default=0, help="clustering seed (default 0)")
    build.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="a bar of images read and tree levels clustered on stderr (default: only on a terminal)",
    )
    add_version_argument(build, lambda: runtime_lines(PROGRAM))
    return parser


def run(args: argparse.Namespace) -> int:
    import cv2

    from vista_edge.loops import save_vocabulary, train_vocabulary
    from vista_edge.progress import StepBar

    paths = expand_images(args.images)
    progress = StepBar(len(paths) + 2, COMMAND, enabled=args.progress)  # images, clustering, writing
    try:
        extractor = cv2.ORB_create()
        descriptor_sets = [image_descriptors(path, extractor, progress) for path in paths]
        progress.begin("cluster")
        vocabulary = train_vocabulary(
            descriptor_sets,
            branching=args.branching,
            depth=args.levels,
            seed=args.seed,
            on_level=lambda level: progress.note(f"cluster level {level}/{args.levels}"),
        )
        progress.advance()
        progress.begin(f"write {args.output}")
        save_vocabulary(vocabulary, args.output)
        progress.advance()
    finally:
        progress.close()
    features = sum(len(d) for d in descriptor_sets)
    print(f"{args.output}: {vocabulary.n_words} words from {features} ORB features of {len(descriptor_sets)} images")
    print(f"use it for loop closure with the setting vocab_path: {args.output}")
    return 0


def image_descriptors(path: Path, extractor: Any, progress: Any) -> Any:
    """ORB descriptors of one training image, preprocessed as a keyframe (224 crop, grey)."""
    import cv2

    from vista_edge.loops.orb import orb_descriptors
    from vista_edge.preprocess import crop_resize, grey

    progress.begin(f"ORB {path.name}")
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputError(f"cannot read image {path}: pass PNG or JPEG files")
    descriptors = orb_descriptors(grey(crop_resize(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))), extractor)
    progress.advance()
    return descriptors


def expand_images(items: Sequence[Path]) -> list[Path]:
    """The image arguments with quoted globs ('dir/*.png', which the shell left alone) expanded, sorted."""
    paths: list[Path] = []
    for item in items:
        if item.exists() or not glob.has_magic(str(item)):
            paths.append(item)
            continue
        matches = sorted(Path(p) for p in glob.glob(str(item)) if Path(p).is_file())
        if not matches:
            raise InputError(f"{item} matches no files: check the folder and the pattern")
        paths += matches
    return paths


def main(argv: Sequence[str] | None = None) -> int:
    return run(build_parser().parse_args(sys.argv[1:] if argv is None else argv))
