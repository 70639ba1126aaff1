"""onnxruntime kept quiet while a session opens, and the one-line cause when a provider did not start.

onnxruntime reports a provider that cannot start in two raw ways: its C++ logger writes coloured
`[E:onnxruntime:…] Failed to load library …` lines to stderr, and its Python wrapper prints an
`*** EP Error *** … Falling back to […] and retrying.` block to stdout. `quiet()` turns the logger
off and keeps the printed blocks while a session opens (anything else printed meanwhile is passed
on); `cause()` then names why: the provider library's own dlopen error (`gpu_libraries.probe`),
else the kept block, read by `provider_causes.diagnose`. The doctor and the run print the same line.
"""

from __future__ import annotations

import contextlib
import io
import re
import sys
import warnings
from collections.abc import Iterator, Sequence

from runtime.onnx import gpu_libraries
from runtime.onnx.provider_causes import Cause, diagnose
from runtime.onnx.providers import BY_ORT_NAME, CPU

ORT_ERROR, ORT_FATAL = 3, 4  # onnxruntime's logger severities: between sessions errors only, none while opening
_EP_ERROR = re.compile(r"\*+ EP Error \*+\n(.*?)\n\*{16,}\n?", re.S)
_ERRORS: dict[str, str] = {}  # ORT provider name -> onnxruntime's text from the last time it did not start


def alias_of(ort_name: str) -> str:
    return BY_ORT_NAME[ort_name].alias if ort_name in BY_ORT_NAME else ort_name


def record(providers: Sequence[str], text: str) -> None:
    """Keep onnxruntime's reason for a session whose `providers` (ORT names) did not all start."""
    for name in providers:
        if name != CPU:
            _ERRORS[name] = text


def ep_error_blocks(printed: str) -> tuple[list[str], str]:
    """The `EP Error` blocks onnxruntime's Python wrapper printed, and the rest of what was printed."""
    return [block.strip() for block in _EP_ERROR.findall(printed)], _EP_ERROR.sub("", printed)


@contextlib.contextmanager
def quiet(providers: Sequence[str]) -> Iterator[None]:
    """onnxruntime's logger off and its printed fallback blocks kept (not shown) while a session opens."""
    import onnxruntime as ort

    printed = io.StringIO()
    ort.set_default_logger_severity(ORT_FATAL)
    try:
        with contextlib.redirect_stdout(printed), warnings.catch_warnings():
            warnings.filterwarnings("ignore", "Specified provider", UserWarning)  # checked by our own plan
            yield
    finally:
        ort.set_default_logger_severity(ORT_ERROR)
        blocks, rest = ep_error_blocks(printed.getvalue())
        for block in blocks:
            record(providers, block)
        if rest:
            sys.stdout.write(rest)


def cause(ort_name: str, build: str) -> Cause:
    """Why `ort_name` did not start here: the provider library's dlopen error first, then onnxruntime's text."""
    alias = alias_of(ort_name)
    text = "\n".join(part for part in (gpu_libraries.probe(alias), _ERRORS.get(ort_name, "")) if part)
    return diagnose(alias, text, gpu_libraries.machine(build))
