"""The export job as a library call: STA model in, verified export folder out.

Stages: trace the three graphs, convert to the requested precision (int8 calibrates the
point head's static convolutions on PyTorch activations of the calibration pairs, not the
verification pair), stamp metadata,
verify against PyTorch on the sample pair (and, with the user's calibration frames, report int8's
error on pairs of those frames too), all in a hidden staging folder inside the
target, on its own file system (removed on any error or stop signal); the files are moved in one
rename each, the manifest last, so a folder with a manifest is always complete and verified. A
variant that misses its tolerance is not written unless `force` is set; an earlier export in
the target is refused unless `overwrite`, and then replaced only once the new one is complete.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import onnx
import torch

from export.model import STA
from export.onnx_export import OPSET, save_graph, stamp_metadata, trace_to_onnx
from export.precision import Feeds, Pairs, convert
from export.samples import calibration_pairs
from export.verify import VerifyReport, compare, onnx_outputs, sample_inputs, torch_reference
from vista_edge import __version__
from vista_edge.contract import (
    MANIFEST_NAME,
    POINT_HEAD,
    PRECISIONS,
    ROLES,
    GraphEntry,
    Manifest,
    graph_io,
    sha256_file,
    write_manifest,
)
from vista_edge.errors import ModelError, OutputError
from vista_edge.output_folder import (
    FILE_SYSTEM_ENTRIES,
    ClaimedFolder,
    claim_output_folder,
    describe_os_error,
    os_error_fix,
    remove_entries,
)
from vista_edge.phases import announce
from vista_edge.preprocess import normalize
from vista_edge.progress import StepBar
from vista_edge.staging import STAGING_MARK, publish, staged_folder
from vista_edge.stop import stop_signals

Progress = Callable[[str], None]  # `print`, or a StepBar, which also shows each stage as it runs


@dataclass(frozen=True)
class ExportRequest:
    output_dir: Path
    precision: str = "fp32"
    verify: bool = True
    force: bool = False
    overwrite: bool = False
    calibration: Pairs = ()  # the user's view pairs (`--calibration-images`); () = the bundled procedural pairs

    def __post_init__(self) -> None:
        if self.precision not in PRECISIONS:
            raise ModelError(f"unknown precision {self.precision!r}; choose one of {', '.join(PRECISIONS)}")


@dataclass(frozen=True)
class ExportResult:
    output_dir: Path
    manifest: Manifest
    report: VerifyReport | None


@contextmanager
def stage(progress: Progress, name: str) -> Iterator[None]:
    """One progress line per stage, with its wall time; a stop signal that an import swallowed ends it here."""
    stop_signals().check()
    announce(name)
    if isinstance(progress, StepBar):
        progress.begin(name)
    start = time.perf_counter()
    yield
    progress(f"{name:<28} {time.perf_counter() - start:7.1f} s")
    if isinstance(progress, StepBar):
        progress.advance()


def _graph_file(role: str) -> str:
    return f"{role}.onnx"


def _export_files() -> set[str]:
    return {MANIFEST_NAME, *(_graph_file(role) for role in ROLES)}


def check_export_folder(folder: Path, overwrite: bool) -> tuple[ClaimedFolder, list[str]]:
    """Check and claim (lock) the target before minutes of work; also the earlier export's files to replace."""
    claim = claim_output_folder(folder, overwrite=overwrite, kind="export")
    try:
        entries = sorted(
            entry.name
            for entry in claim.path.iterdir()
            if not entry.name.startswith(STAGING_MARK) and entry.name not in FILE_SYSTEM_ENTRIES
        )
        foreign = [name for name in entries if name not in _export_files()]
        if foreign:
            raise OutputError(
                f"{folder} holds files that are not an export ({', '.join(foreign[:3])}): choose another -o"
            )
        if entries and not overwrite:
            raise OutputError(f"{folder} holds an earlier export: pass --overwrite to replace it, or choose another -o")
    except BaseException:
        claim.release()
        raise
    return claim, entries


def export_model(
    model: STA,
    checkpoint_sha256: str,
    request: ExportRequest,
    progress: Progress = print,
    claimed: tuple[ClaimedFolder, list[str]] | None = None,
) -> ExportResult:
    """Export, verify and write one precision of `model` into `request.output_dir`.

    `claimed`: what `check_export_folder` returned for it (the caller then releases it); else it
    is checked and claimed here for the export's duration.
    """
    if claimed is not None:
        return _export(model, checkpoint_sha256, request, progress, claimed[1])
    claim, earlier = check_export_folder(request.output_dir, request.overwrite)
    try:
        return _export(model, checkpoint_sha256, request, progress, earlier)
    finally:
        claim.release()


def _export(
    model: STA, checkpoint_sha256: str, request: ExportRequest, progress: Progress, earlier: list[str]
) -> ExportResult:
    out = request.output_dir
    config = model.config.to_json()
    graphs = {
        role: GraphEntry(role, _graph_file(role), "", graph_io(role, config["enc_embed_dim"], config["dec_embed_dim"]))
        for role in ROLES
    }
    draft = Manifest(request.precision, OPSET, __version__, checkpoint_sha256, config, graphs)
    with staged_folder(out) as staging:
        for role in ROLES:
            with stage(progress, f"export {role} ({request.precision})"):
                calibration = (
                    point_head_calibration(model, request.calibration)
                    if role == POINT_HEAD and request.precision == "int8"
                    else ()
                )
                if isinstance(progress, StepBar):
                    progress.note(f"export {role}: trace")
                traced = trace_to_onnx(role, model)
                if isinstance(progress, StepBar) and request.precision != "fp32":
                    progress.note(f"export {role}: {'quantise' if request.precision == 'int8' else 'convert'}")
                proto = convert(traced, request.precision, calibration)
                del traced
                stamp_metadata(proto, draft.graph_metadata(role))
                onnx.checker.check_model(proto)
                _save(proto, staging / _graph_file(role), out)
                del proto
        report = _verify(model, staging, request, progress) if request.verify else None
        frames_report = _verify_frames(model, staging, request, progress) if report and request.calibration else None
        with stage(progress, "write"):
            hashed = {}
            for role in ROLES:
                staged = staging / _graph_file(role)
                hashed[role] = GraphEntry(role, staged.name, sha256_file(staged), graphs[role].io)
            verification = report.to_json() if report else {}
            if report and frames_report:
                verification["calibration_frames"] = frames_report.to_json() | {"pairs": len(request.calibration)}
            manifest = Manifest(request.precision, OPSET, __version__, checkpoint_sha256, config, hashed, verification)
            try:
                write_manifest(staging, manifest)
                # the manifest goes first: a half-replaced folder never looks like a complete export
                remove_entries(out, sorted(earlier, key=lambda name: name != MANIFEST_NAME))
                publish(staging, out)  # the manifest last
            except OSError as err:
                raise OutputError(
                    f"cannot write {out} ({describe_os_error(err, out)}): {os_error_fix(err, out)}"
                ) from None
    return ExportResult(out, manifest, report)


def _save(proto: onnx.ModelProto, path: Path, out: Path) -> None:
    """One graph into the staging folder; a full disk or a file-size limit is one line naming it."""
    try:
        save_graph(proto, path)
    except OSError as err:
        raise OutputError(
            f"cannot write {path.name} in {out} ({describe_os_error(err, out)}): {os_error_fix(err, out)}"
        ) from None


def point_head_calibration(model: STA, pairs: Pairs = ()) -> Feeds:
    """Point-head inputs of both views of the calibration pairs, for int8's static activation ranges.

    `pairs`: the user's frames; none given, the bundled procedural pairs. PyTorch's activations
    stand in for the exported fp32 graphs' (equal within 2e-5).
    """
    feeds = []
    for view_i, view_j in pairs or calibration_pairs():
        image_i, image_j = torch.from_numpy(normalize(view_i)), torch.from_numpy(normalize(view_j))
        with torch.no_grad():
            tokens_i, tokens_j = model.encode(image_i), model.encode(image_j)
            out = model.decode(tokens_i, tokens_j)
        feeds += [
            {"tokens": tokens.numpy(), "hidden": hidden.numpy()}
            for tokens, hidden in ((tokens_i, out.hidden_ij), (tokens_j, out.hidden_ji))
        ]
    return feeds


def _verify(model: STA, staging: Path, request: ExportRequest, progress: Progress) -> VerifyReport:
    with stage(progress, "verify against PyTorch"):
        image_i, image_j = sample_inputs()
        reference = torch_reference(model, image_i, image_j)
        outputs = onnx_outputs({role: staging / _graph_file(role) for role in ROLES}, image_i, image_j)
        report = compare(request.precision, outputs, reference)
    progress(f"  {report.summary()}")
    failures = report.failures()
    if failures and not request.force:
        raise ModelError(
            f"{request.precision} graphs miss their tolerance ({'; '.join(failures)}); nothing written, "
            "rerun with --force to keep them"
        )
    if failures:
        progress(f"  WARNING: writing despite: {'; '.join(failures)} (--force)")
    return report


FRAME_CHECK_PAIRS = 4  # pairs of the user's frames that verification runs through both networks


def _verify_frames(model: STA, staging: Path, request: ExportRequest, progress: Progress) -> VerifyReport:
    """The int8 error on pairs of the user's own frames, worst over the pairs; reported, not gated."""
    with stage(progress, "verify on your frames"):
        pairs = request.calibration
        chosen = sorted({round(k * (len(pairs) - 1) / max(FRAME_CHECK_PAIRS - 1, 1)) for k in range(FRAME_CHECK_PAIRS)})
        reports = []
        for index in chosen[: len(pairs)]:
            image_i, image_j = (normalize(view) for view in pairs[index])
            reference = torch_reference(model, image_i, image_j)
            outputs = onnx_outputs({role: staging / _graph_file(role) for role in ROLES}, image_i, image_j)
            reports.append(compare(request.precision, outputs, reference))
    worst = VerifyReport(
        request.precision,
        {name: max(r.errors[name] for r in reports) for name in reports[0].errors},
        min(r.tokens_cosine for r in reports),
    )
    progress(f"  on {len(reports)} pairs of your frames: {worst.summary()}")
    if worst.failures():
        progress(f"  WARNING: on your frames {'; '.join(worst.failures())} (the export check is on the bundled pair)")
    return worst
