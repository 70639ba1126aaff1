"""Execution providers: `--providers`, and the one table of per-provider options.

`PROVIDERS` is the only place that knows each provider's options (RapidOCR's `provider_config`
idea): its ORT name, what `name:DEVICE` sets, each option's type, default and ORT key, and the
install fix when the build lacks it. `parse_choice` checks what the user typed (one-line
`ConfigError`s, closest-name hints) without importing onnxruntime; `plan` turns a choice into
the ordered `(provider, options)` list for `onnxruntime.InferenceSession`, CPU last, dropping
providers this build does not have and saying why.

TensorRT engines and timing caches, and OpenVINO's compiled blobs, go to a per-model cache
folder, `$XDG_CACHE_HOME/vista-edge/engines/<model digest>/` (default `~/.cache`), built at the
first start and reused after (`tensorrt.cache_dir=DIR` / `openvino.cache_dir=DIR` move them).
"""

from __future__ import annotations

import difflib
import hashlib
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vista_edge.errors import ConfigError

CPU = "CPUExecutionProvider"


# ---- the options table --------------------------------------------------------------------------


@dataclass(frozen=True)
class Context:
    """What an option's ORT value may depend on."""

    cache_dir: Path  # this model's cache folder (per provider subfolders)


@dataclass(frozen=True)
class Option:
    """One provider option: `--provider-option PROVIDER.NAME=VALUE`."""

    name: str
    kind: type  # bool, int, float or str
    default: Any
    help: str
    to_ort: Callable[[Any, Context], Mapping[str, Any]]  # -> provider options (or `session.*` config keys)
    choices: tuple[str, ...] = ()


@dataclass(frozen=True)
class Provider:
    alias: str
    ort_name: str
    device_option: str | None  # what `alias:DEVICE` sets
    install: str  # the fix when this onnxruntime build has no such provider (why one in the build did not
    # start is diagnosed from onnxruntime's own text: runtime.onnx.start_failures)
    options: tuple[Option, ...]

    def option(self, name: str) -> Option:
        for option in self.options:
            if option.name == name:
                return option
        names = [o.name for o in self.options]
        hint = difflib.get_close_matches(name, names, n=1)
        guess = f" (did you mean {hint[0]}?)" if hint else ""
        raise ConfigError(f"{self.alias} has no option {name!r}{guess}; its options: {', '.join(names)}")


def _key(ort_key: str) -> Callable[[Any, Context], Mapping[str, Any]]:
    return lambda value, _: {ort_key: value}


def _bytes(ort_key: str) -> Callable[[Any, Context], Mapping[str, Any]]:
    return lambda value, _: {ort_key: int(value * 2**30)} if value > 0 else {}


def _unless_empty(ort_key: str) -> Callable[[Any, Context], Mapping[str, Any]]:
    return lambda value, _: {ort_key: value} if value not in ("", 0) else {}


def _cache(enable_key: str, path_key: str, folder: str) -> Callable[[Any, Context], Mapping[str, Any]]:
    return lambda on, ctx: {enable_key: True, path_key: str(ctx.cache_dir / folder)} if on else {enable_key: False}


GPU_INSTALL = (
    "install the GPU build in place of {build}: pip uninstall -y {build} && pip install -e '.[%s]' "
    "(driver < 580: '.[%s-cu12]'; Jetson: JetPack's onnxruntime-gpu wheel, see the README)"
)

PROVIDERS: tuple[Provider, ...] = (
    Provider(
        "tensorrt",
        "TensorrtExecutionProvider",
        "device",
        GPU_INSTALL % ("tensorrt", "tensorrt"),
        (
            Option("device", int, 0, "CUDA device id", _key("device_id")),
            Option("fp16", bool, True, "let TensorRT run layers in fp16", _key("trt_fp16_enable")),
            Option(
                "engine_cache",
                bool,
                True,
                "keep built engines in the model's cache folder (built once, reused)",
                _cache("trt_engine_cache_enable", "trt_engine_cache_path", "tensorrt"),
            ),
            Option(
                "timing_cache",
                bool,
                True,
                "keep TensorRT's layer timing cache there too",
                _cache("trt_timing_cache_enable", "trt_timing_cache_path", "tensorrt"),
            ),
            Option("workspace_gb", float, 2.0, "builder workspace, GiB", _bytes("trt_max_workspace_size")),
            Option("cache_dir", str, "", "cache folder instead of the per-model default", lambda *_: {}),
        ),
    ),
    Provider(
        "cuda",
        "CUDAExecutionProvider",
        "device",
        GPU_INSTALL % ("gpu", "gpu"),
        (
            Option("device", int, 0, "CUDA device id", _key("device_id")),
            Option(
                "conv_algo",
                str,
                "EXHAUSTIVE",
                "cuDNN convolution algorithm search",
                _key("cudnn_conv_algo_search"),
                ("EXHAUSTIVE", "HEURISTIC", "DEFAULT"),
            ),
            Option("memory_gb", float, 0.0, "arena limit, GiB (0: no limit)", _bytes("gpu_mem_limit")),
        ),
    ),
    Provider(
        "openvino",
        "OpenVINOExecutionProvider",
        "device",
        "install the OpenVINO build in place of {build}: pip uninstall -y {build} && pip install -e '.[openvino]'",
        (
            Option("device", str, "CPU", "device type: CPU, GPU, GPU.1, NPU, AUTO:GPU,CPU …", _key("device_type")),
            Option(
                "precision",
                str,
                "",
                "inference precision hint (default: the device's own)",
                _unless_empty("precision"),
                ("", "FP32", "FP16", "ACCURACY"),
            ),
            Option("threads", int, 0, "CPU threads (0: OpenVINO's default)", _unless_empty("num_of_threads")),
            Option(
                "model_cache",
                bool,
                True,
                "keep compiled models in the model's cache folder",
                lambda on, ctx: {"cache_dir": str(ctx.cache_dir / "openvino")} if on else {},
            ),
            Option("cache_dir", str, "", "cache folder instead of the per-model default", lambda *_: {}),
        ),
    ),
    Provider(
        "cpu",
        CPU,
        None,
        "",
        (
            Option(
                "threads",
                int,
                0,
                "intra-op threads (0: one per physical core)",
                _unless_empty("intra_op_num_threads"),
            ),
            Option(
                "spinning",
                bool,
                True,
                "let idle threads spin (off: less CPU beside other work, slower)",
                lambda on, _: {"session.intra_op.allow_spinning": "1" if on else "0"},
            ),
        ),
    ),
)
BY_ALIAS = {provider.alias: provider for provider in PROVIDERS}
BY_ORT_NAME = {provider.ort_name: provider for provider in PROVIDERS}
ALIASES = {**BY_ALIAS, "trt": BY_ALIAS["tensorrt"], "ov": BY_ALIAS["openvino"]}
HINTS = {"gpu": "cuda or tensorrt", "nvidia": "cuda or tensorrt", "npu": "openvino:NPU", "igpu": "openvino:GPU"}
DEFAULT_ORDER = ("tensorrt", "cuda", "cpu")  # a build without TensorRT/CUDA drops them silently


def lookup(name: str) -> Provider:
    """A provider by alias (tensorrt, trt, cuda, openvino, ov, cpu) or full ORT name."""
    found = ALIASES.get(name.lower()) or BY_ORT_NAME.get(name)
    if found is None:
        hint = [HINTS[name.lower()]] if name.lower() in HINTS else difflib.get_close_matches(name.lower(), ALIASES, n=1)
        guess = f" (did you mean {hint[0]}?)" if hint else ""
        raise ConfigError(
            f"unknown execution provider {name!r}{guess}; use tensorrt, cuda, openvino, cpu "
            "(or openvino:GPU, cuda:1), in order of preference"
        )
    return found


# ---- what the user chose ------------------------------------------------------------------------


@dataclass(frozen=True)
class ProviderChoice:
    """`--providers` and `--provider-option` as typed, validated; picklable (it crosses a spawn).

    `order` is the provider aliases in preference order (None: the default order);
    `values` the options set, as `(alias, option, value)`.
    """

    order: tuple[str, ...] | None = None
    values: tuple[tuple[str, str, Any], ...] = ()

    def value(self, alias: str, name: str) -> Any:
        for key, option, value in reversed(self.values):
            if (key, option) == (alias, name):
                return value
        return BY_ALIAS[alias].option(name).default

    def is_set(self, alias: str, name: str) -> bool:
        return any((key, option) == (alias, name) for key, option, _ in self.values)

    def with_default(self, alias: str, name: str, value: Any) -> ProviderChoice:
        """This choice, with `alias.name` set to `value` unless the user set it."""
        if value is None or self.is_set(alias, name):
            return self
        return ProviderChoice(self.order, ((alias, name, value), *self.values))

    @property
    def explicit(self) -> bool:
        return self.order is not None

    @property
    def aliases(self) -> tuple[str, ...]:
        """The order with CPU last, always there (it runs whatever the others cannot)."""
        order = [alias for alias in (self.order or DEFAULT_ORDER) if alias != "cpu"]
        return (*dict.fromkeys(order), "cpu")


_TRUE, _FALSE = ("1", "true", "yes", "on"), ("0", "false", "no", "off")


def parse_value(provider: Provider, option: Option, text: str) -> Any:
    where = f"{provider.alias}.{option.name}={text}"
    if option.kind is bool:
        if text.lower() in _TRUE + _FALSE:
            return text.lower() in _TRUE
        raise ConfigError(f"{where}: {option.name} is true or false")
    if option.kind in (int, float):
        try:
            value = option.kind(text)
        except ValueError:
            raise ConfigError(f"{where}: {option.name} is a number ({option.help})") from None
        if value < 0:
            raise ConfigError(f"{where}: {option.name} cannot be negative")
        return value
    if option.choices:
        upper = text.upper()
        if upper not in option.choices:
            raise ConfigError(f"{where}: choose one of {', '.join(c for c in option.choices if c)}")
        return upper
    return text


def parse_choice(providers: str | Sequence[str] | None = None, options: Sequence[str] = ()) -> ProviderChoice:
    """`"tensorrt,cuda,cpu"` / `"openvino:GPU,cpu"` / `["CUDAExecutionProvider", …]`, plus `KEY=VALUE`s.

    Options are `PROVIDER.OPTION=VALUE` (`tensorrt.fp16=false`, `cuda.conv_algo=heuristic`,
    `cpu.threads=2`); each must belong to a provider in the order (CPU always is).
    """
    order: list[str] | None = None
    values: list[tuple[str, str, Any]] = []
    if providers is not None:
        items = providers.split(",") if isinstance(providers, str) else list(providers)
        items = [item.strip() for item in items if item.strip()]
        if not items:
            raise ConfigError("--providers is empty: give e.g. tensorrt,cuda,cpu or openvino:GPU,cpu")
        order = []
        for item in items:
            name, sep, device = item.partition(":")
            provider = lookup(name.strip())
            if sep:
                if provider.device_option is None or not device:
                    raise ConfigError(f"--providers {item!r}: {provider.alias} takes no device (e.g. cuda:0)")
                option = provider.option(provider.device_option)
                values.append((provider.alias, option.name, parse_value(provider, option, device)))
            order.append(provider.alias)
    chosen = ProviderChoice(None if order is None else tuple(order))
    for item in options:
        key, sep, text = item.partition("=")
        alias, dot, name = key.partition(".")
        if not sep or not dot:
            raise ConfigError(f"--provider-option {item!r} must be PROVIDER.OPTION=VALUE, e.g. tensorrt.fp16=false")
        provider = lookup(alias.strip())
        option = provider.option(name.strip())
        if provider.alias not in chosen.aliases:
            raise ConfigError(
                f"--provider-option {item!r}: {provider.alias} is not in --providers {','.join(chosen.aliases)}"
            )
        values.append((provider.alias, option.name, parse_value(provider, option, text.strip())))
    return ProviderChoice(chosen.order, tuple(values))


def as_choice(providers: ProviderChoice | str | Sequence[str] | None, options: Sequence[str] = ()) -> ProviderChoice:
    if isinstance(providers, ProviderChoice):
        if not options:
            return providers
        added = parse_choice(providers.order, options)
        return ProviderChoice(providers.order, providers.values + added.values)
    return parse_choice(providers, options)


# ---- the plan for one model ---------------------------------------------------------------------


def engine_cache_root() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "vista-edge" / "engines"


def model_digest(graph_sha256s: Iterable[str]) -> str:
    """A short key of the model's graphs: engines built for one export are never used for another."""
    return hashlib.sha256("".join(sorted(graph_sha256s)).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Skipped:
    alias: str
    reason: str


@dataclass(frozen=True)
class ProviderPlan:
    """The ordered `(ORT name, options)` list for InferenceSession, session config, and what was dropped."""

    providers: tuple[tuple[str, dict[str, Any]], ...]
    session_config: dict[str, Any]
    skipped: tuple[Skipped, ...] = ()
    cache_dirs: tuple[Path, ...] = field(default=())

    @property
    def names(self) -> list[str]:
        return [name for name, _ in self.providers]

    def describe(self) -> str:
        return ", ".join(BY_ORT_NAME[name].alias if name in BY_ORT_NAME else name for name in self.names)


def provider_options(provider: Provider, choice: ProviderChoice, context: Context) -> dict[str, Any]:
    options: dict[str, Any] = {}
    for option in provider.options:
        options.update(option.to_ort(choice.value(provider.alias, option.name), context))
    return options


def plan(choice: ProviderChoice, available: Sequence[str], cache_dir: Path, build: str = "onnxruntime") -> ProviderPlan:
    """The providers of `choice` this build has, in order, CPU last, with their options.

    A provider named in `--providers` but missing from the build is a `Skipped` with the install
    fix (the default order drops them silently); `build` is the installed onnxruntime distribution
    the fix replaces. Cache folders are returned, not created.
    """
    providers, skipped, cache_dirs = [], [], []
    session_config: dict[str, Any] = {}
    for alias in choice.aliases:
        provider = BY_ALIAS[alias]
        custom = choice.value(alias, "cache_dir") if any(o.name == "cache_dir" for o in provider.options) else ""
        context = Context(Path(custom).expanduser() if custom else cache_dir)
        options = provider_options(provider, choice, context)
        if provider.ort_name not in available:
            if choice.explicit:
                fix = provider.install.format(build=build)
                skipped.append(Skipped(alias, f"not in this onnxruntime build ({build}): {fix}"))
            continue
        if alias == "cpu":
            session_config.update(options)
            options = {}
        for key in [k for k in options if k.endswith(("_cache_path", "cache_dir"))]:
            cache_dirs.append(Path(options[key]))
        providers.append((provider.ort_name, options))
    return ProviderPlan(tuple(providers), session_config, tuple(skipped), tuple(dict.fromkeys(cache_dirs)))


def options_help() -> str:
    """The table, for `--help` and the README."""
    lines = []
    for provider in PROVIDERS:
        cells = [f"{o.name}={o.default!r}" for o in provider.options]
        lines.append(f"{provider.alias}: {', '.join(cells)}")
    return "; ".join(lines)
