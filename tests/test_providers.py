"""runtime.onnx builds and providers: installed-build check, `--providers` parsing, options table, plan (CPU)."""

from __future__ import annotations

import pickle
from pathlib import Path
from types import SimpleNamespace

import pytest

from runtime.onnx.builds import InstallError, check_single_build, installed_builds, is_onnxruntime_build
from runtime.onnx.providers import (
    CPU,
    PROVIDERS,
    ProviderChoice,
    as_choice,
    model_digest,
    parse_choice,
    plan,
)
from vista_edge.errors import ConfigError

TRT, CUDA, OV = "TensorrtExecutionProvider", "CUDAExecutionProvider", "OpenVINOExecutionProvider"
ALL = [TRT, CUDA, OV, CPU]


def _dist(name: str, version: str = "1.0") -> SimpleNamespace:
    return SimpleNamespace(metadata={"Name": name}, version=version)


@pytest.mark.parametrize(
    ("name", "build"),
    [
        ("onnxruntime", True),
        ("onnxruntime-gpu", True),
        ("onnxruntime_openvino", True),
        ("onnxruntime-directml", True),
        ("ort-nightly-gpu", True),
        ("onnxruntime-extensions", False),
        ("onnxruntime-genai", False),
        ("onnx", False),
        ("onnxconverter-common", False),
    ],
)
def test_which_distributions_are_builds(name: str, build: bool) -> None:
    assert is_onnxruntime_build(name) is build


def test_two_builds_are_one_line_with_the_fix() -> None:
    dists = [_dist("onnxruntime", "1.32.0"), _dist("onnxruntime_gpu", "1.31.1"), _dist("numpy"), _dist("onnxruntime")]
    assert installed_builds(dists) == [("onnxruntime", "1.32.0"), ("onnxruntime-gpu", "1.31.1")]
    with pytest.raises(InstallError) as err:
        check_single_build(dists)
    message = str(err.value)
    assert "\n" not in message and "onnxruntime 1.32.0, onnxruntime-gpu 1.31.1" in message
    assert "pip uninstall -y onnxruntime onnxruntime-gpu" in message and "'.[gpu]'" in message
    with pytest.raises(InstallError, match=r"no onnxruntime is installed: pip install -e '\.\[cpu\]'"):
        check_single_build([_dist("numpy")])
    assert check_single_build([_dist("onnxruntime-openvino", "1.24.1")]) == ("onnxruntime-openvino", "1.24.1")


def test_this_environment_has_exactly_one_build() -> None:
    assert check_single_build() == ("onnxruntime", installed_builds()[0][1])


def test_order_devices_and_options() -> None:
    choice = parse_choice("tensorrt, cuda:1 ,cpu", ["tensorrt.fp16=false", "cpu.threads=2", "cuda.conv_algo=heuristic"])
    assert choice.aliases == ("tensorrt", "cuda", "cpu")
    assert choice.value("cuda", "device") == 1 and choice.value("tensorrt", "device") == 0
    assert choice.value("tensorrt", "fp16") is False and choice.value("cpu", "threads") == 2
    assert choice.value("cuda", "conv_algo") == "HEURISTIC"
    assert parse_choice("cpu,cuda").aliases == ("cuda", "cpu")  # CPU runs what the others cannot: always last
    assert parse_choice(["CUDAExecutionProvider", "CPUExecutionProvider"]).aliases == ("cuda", "cpu")
    assert parse_choice("openvino:GPU").value("openvino", "device") == "GPU"
    assert parse_choice(None).aliases == ("tensorrt", "cuda", "cpu") and not parse_choice(None).explicit
    assert parse_choice("trt,ov").aliases == ("tensorrt", "openvino", "cpu")
    later = parse_choice("cpu", ["cpu.threads=1", "cpu.threads=3"])
    assert later.value("cpu", "threads") == 3
    assert later.with_default("cpu", "threads", 8).value("cpu", "threads") == 3
    assert parse_choice("cpu").with_default("cpu", "threads", 8).value("cpu", "threads") == 8
    assert pickle.loads(pickle.dumps(choice)) == choice  # crosses the keyframe process's spawn
    merged = as_choice(choice, ["cuda.memory_gb=2"])
    assert merged.value("cuda", "device") == 1 and merged.value("cuda", "memory_gb") == 2.0
    assert as_choice(choice) is choice and as_choice("cuda:1").value("cuda", "device") == 1


@pytest.mark.parametrize(
    ("providers", "options", "fragment"),
    [
        ("gpu", [], "unknown execution provider 'gpu' (did you mean cuda or tensorrt?)"),
        ("tensorrtt", [], "did you mean tensorrt?"),
        ("", [], "--providers is empty"),
        ("cpu:0", [], "cpu takes no device"),
        ("cuda:x", [], "cuda.device=x: device is a number"),
        ("cuda", ["cuda.device=-1"], "cannot be negative"),
        ("tensorrt", ["tensorrt.fp61=false"], "tensorrt has no option 'fp61' (did you mean fp16?)"),
        ("tensorrt", ["tensorrt.fp16=maybe"], "fp16 is true or false"),
        ("cuda", ["cuda.conv_algo=fast"], "choose one of EXHAUSTIVE, HEURISTIC, DEFAULT"),
        ("cuda", ["fp16=false"], "must be PROVIDER.OPTION=VALUE"),
        ("cpu", ["tensorrt.fp16=false"], "tensorrt is not in --providers cpu"),
    ],
)
def test_bad_choices_are_one_line_config_errors(providers: str, options: list[str], fragment: str) -> None:
    with pytest.raises(ConfigError) as err:
        parse_choice(providers, options)
    assert fragment in str(err.value) and "\n" not in str(err.value)


def test_plan_options_and_cache_folder(tmp_path: Path) -> None:
    choice = parse_choice("tensorrt,cuda:1,openvino:NPU", ["tensorrt.workspace_gb=4", "cpu.spinning=false"])
    result = plan(choice, ALL, tmp_path / "abc")
    assert result.names == ALL
    trt, cuda, ov, cpu = (dict(options) for _, options in result.providers)
    assert trt["trt_fp16_enable"] is True and trt["trt_max_workspace_size"] == 4 * 2**30 and trt["device_id"] == 0
    assert trt["trt_engine_cache_enable"] and trt["trt_engine_cache_path"] == str(tmp_path / "abc" / "tensorrt")
    assert trt["trt_timing_cache_enable"] and trt["trt_timing_cache_path"] == str(tmp_path / "abc" / "tensorrt")
    assert cuda == {"device_id": 1, "cudnn_conv_algo_search": "EXHAUSTIVE"}
    assert ov == {"device_type": "NPU", "cache_dir": str(tmp_path / "abc" / "openvino")}
    assert cpu == {} and result.session_config == {"session.intra_op.allow_spinning": "0"}
    assert result.cache_dirs == (tmp_path / "abc" / "tensorrt", tmp_path / "abc" / "openvino")
    assert not any(folder.exists() for folder in result.cache_dirs)  # plan() only names them
    moved = plan(
        parse_choice("tensorrt", [f"tensorrt.cache_dir={tmp_path / 'mine'}", "tensorrt.timing_cache=off"]),
        ALL,
        tmp_path,
    )
    trt = dict(moved.providers[0][1])
    assert (
        trt["trt_engine_cache_path"] == str(tmp_path / "mine" / "tensorrt") and trt["trt_timing_cache_enable"] is False
    )
    precise = plan(
        parse_choice("openvino", ["openvino.precision=fp16", "openvino.threads=2", "cpu.threads=1"]), ALL, tmp_path
    )
    assert dict(precise.providers[0][1])["precision"] == "FP16" and dict(precise.providers[0][1])["num_of_threads"] == 2
    assert precise.session_config["intra_op_num_threads"] == 1


def test_plan_skips_what_the_build_lacks_and_says_why(tmp_path: Path) -> None:
    explicit = plan(parse_choice("tensorrt,cuda,cpu"), [CUDA, CPU], tmp_path, build="onnxruntime-gpu")
    assert explicit.names == [CUDA, CPU]
    (skipped,) = explicit.skipped
    assert skipped.alias == "tensorrt" and "not in this onnxruntime build (onnxruntime-gpu)" in skipped.reason
    cpu_only = plan(parse_choice("openvino:GPU,cpu"), [CPU], tmp_path)
    assert cpu_only.names == [CPU] and "pip install -e '.[openvino]'" in cpu_only.skipped[0].reason
    default = plan(ProviderChoice(), [CPU], tmp_path)
    assert default.names == [CPU] and default.skipped == ()  # the default order drops them silently
    assert plan(ProviderChoice(), ALL, tmp_path).names == [TRT, CUDA, CPU]  # OpenVINO only when asked for


def test_table_is_complete() -> None:
    for provider in PROVIDERS:
        names = [option.name for option in provider.options]
        assert len(names) == len(set(names))
        if provider.device_option:
            assert provider.device_option in names
        for option in provider.options:
            assert isinstance(option.default, option.kind) and option.help
    assert model_digest(["b", "a"]) == model_digest(["a", "b"]) != model_digest(["a", "c"])
