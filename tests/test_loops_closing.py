"""Loop closing on a rendered lap (`loop2_short`): both retrievals find the revisit, and only true ones.

The BoW vocabulary is trained here from scikit-image sample photos that the scene does NOT use,
round-tripped through the DBoW text format, and loaded like ORBvoc.txt would be. Keyframes are
every 3rd frame (50 views), so the last views are > loop_dist_min views after the first.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import skimage.data
from conftest import TINY_MODEL
from oracle_frontend import patch_tokens, render_sequence

from vista_edge.frontend import EncodedView
from vista_edge.loops import BowRetrieval, LoopDetector, TokenRetrieval, save_vocabulary, train_vocabulary
from vista_edge.loops.orb import orb_descriptors
from vista_edge.preprocess import crop_resize, grey

STRIDE = 3
TRAINING_PHOTOS = ("coins", "page", "hubble_deep_field", "immunohistochemistry", "horse", "clock", "retina", "grass")


def training_descriptors(crops_per_photo: int = 6, seed: int = 0) -> list[np.ndarray]:
    """ORB descriptors of random crops of sample photos, preprocessed like SLAM keyframes."""
    rng = np.random.default_rng(seed)
    sets = []
    for name in TRAINING_PHOTOS:
        photo = np.asarray(getattr(skimage.data, name)())
        photo = np.stack([photo] * 3, axis=-1) if photo.ndim == 2 else photo[..., :3]
        height, width = photo.shape[:2]
        for _ in range(crops_per_photo):
            fraction = rng.uniform(0.35, 1.0)
            h, w = int(height * fraction), int(width * fraction)
            top, left = rng.integers(0, height - h + 1), rng.integers(0, width - w + 1)
            crop = np.ascontiguousarray(photo[top : top + h, left : left + w], dtype=np.uint8)
            sets.append(orb_descriptors(grey(crop_resize(crop))))
    return sets


@pytest.fixture(scope="module")
def keyframes() -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(224 RGB view, 224 grey view, world_T_cam) of every STRIDE-th frame."""
    import seqio  # the scenes tool's reader (oracle_frontend put it on the path)

    sequence = seqio.Sequence(str(render_sequence("loop2_short")))
    views = []
    for frame in range(0, len(sequence), STRIDE):
        view = crop_resize(sequence.rgb(frame))
        views.append((view, grey(view), sequence.pose(frame)))
    return views


@pytest.fixture(scope="module")
def vocabulary_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("vocab") / "samples_voc.txt"
    save_vocabulary(train_vocabulary(training_descriptors(), branching=10, depth=4), path)
    return path


def _run(retrieval, keyframes, encode=lambda view: EncodedView(patch_tokens(view))) -> dict[int, list[int]]:
    detector = LoopDetector(retrieval)
    found = {}
    for view_id, (view, grey_view, _) in enumerate(keyframes):
        detector.add_keyframe(view_id, grey_view, encode(view))
        if candidates := detector.candidates(view_id):
            found[view_id] = candidates
    return found


def _revisits(keyframes, i: int, j: int) -> bool:
    """Ground truth: cameras within 0.6 m looking within 40 degrees of each other."""
    pose_i, pose_j = keyframes[i][2], keyframes[j][2]
    close = np.linalg.norm(pose_i[:3, 3] - pose_j[:3, 3]) < 0.6
    cos_angle = float(pose_i[:3, 2] @ pose_j[:3, 2])
    return bool(close and cos_angle > np.cos(np.radians(40)))


@pytest.mark.parametrize("kind", ["bow", "tokens"])
def test_last_view_closes_the_loop_with_the_first_views(kind: str, keyframes, vocabulary_path: Path) -> None:
    retrieval = BowRetrieval.from_vocabulary(vocabulary_path) if kind == "bow" else TokenRetrieval()
    found = _run(retrieval, keyframes)
    last = len(keyframes) - 1
    assert last in found, f"no loop candidate for the last view ({kind}): {found}"
    assert found[last][0] <= 4  # frames 0..12, the start of the lap
    for i, candidates in found.items():
        for j in candidates:
            assert _revisits(keyframes, i, j), f"{kind}: false loop {i} -> {j}"
    # the pair also ranks first when scored from the start of the lap
    ids, scores = retrieval.similarities(0)
    far = ids > 40
    assert ids[far][np.argmax(scores[far])] >= last - 4


def test_token_retrieval_on_exported_encoder_tokens(keyframes) -> None:
    """The tiny exported model (synthetic weights) still gives tokens that close the lap."""
    from runtime.onnx.frontend import OnnxFrontend

    frontend = OnnxFrontend(TINY_MODEL, providers=["cpu"])
    found = _run(TokenRetrieval(), keyframes, encode=frontend.encode)
    late = [i for i in found if i >= len(keyframes) - 6]
    assert late, f"no loop candidate for the last views: {found}"
    assert all(found[i][0] <= 4 for i in late)
    assert all(_revisits(keyframes, i, j) for i, candidates in found.items() for j in candidates)


def test_vocabulary_cache_is_written_next_to_the_text(vocabulary_path: Path) -> None:
    BowRetrieval.from_vocabulary(vocabulary_path)
    assert vocabulary_path.with_name(vocabulary_path.name + ".npz").is_file()
