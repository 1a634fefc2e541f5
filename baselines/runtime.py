"""How a training process runs on its machine, applied once by the trainer (``train.build``): the device
check, torch's thread count, glibc's allocator on CPU, bfloat16's availability and ``--deterministic``."""

from __future__ import annotations

import ctypes
import os
import sys

import torch


def usable_devices() -> list[str]:
    """The devices a run may name here: cpu, and cuda with its indices where torch sees CUDA devices."""
    if not torch.cuda.is_available():
        return ["cpu"]
    return ["cpu", "cuda", *(f"cuda:{i}" for i in range(torch.cuda.device_count()))]


def check_device(device, here: bool = True) -> torch.device:
    """``device`` as a torch device, refused in one line naming the devices torch can use here: a name torch
    does not know (``nonsense``, ``""``), a kind MangoBench does not train on (``mps``, ``meta``) or a CUDA device
    torch does not see. ``here=False``: only the name (a cluster's machines may have GPUs this one lacks)."""
    parsed, problem = _parsed_device(device, here)
    if problem:
        raise ValueError(f"--device {device!r} {problem}")
    return parsed


def device_flag(text: str) -> str:
    """``check_device`` as an argparse type: a bad --device is the parser's one-line error."""
    import argparse

    _, problem = _parsed_device(text)
    if problem:
        raise argparse.ArgumentTypeError(f"{text!r} {problem}")
    return text


def _parsed_device(device, here: bool = True) -> tuple[torch.device | None, str | None]:
    usable = usable_devices() if here else ["cpu", "cuda", "cuda:N"]
    try:
        parsed = torch.device(device)
    except (RuntimeError, TypeError):
        parsed = None
    if here and parsed is not None and parsed.type == "cuda" and not torch.cuda.is_available():
        return None, "requested but torch sees no CUDA device; use --device cpu"
    if parsed is None or parsed.type not in ("cpu", "cuda") or (here and parsed.type == "cuda" and str(parsed) not in usable):
        return None, f"is not a device torch can use here; use {' or '.join(usable)}"
    return parsed, None


def prepare_process(device, deterministic: bool = False, threads: int = 0, precision: str = "fp32"):
    """The process-wide settings a training run on ``device`` wants, before its first step; ``threads``: torch's
    intra-op threads (0 keeps torch's default; a bit-exact resume on CPU needs the run's count). ``precision``
    ``"bf16"`` warns where bfloat16 would be emulated."""
    device = check_device(device)
    if threads:
        torch.set_num_threads(int(threads))
    if device.type == "cpu":
        keep_freed_memory()  # no page faults on the step's large activations
    if deterministic:
        use_deterministic_algorithms()
    if precision == "bf16":
        warn_if_bf16_emulated(device)
    return device


def use_deterministic_algorithms():
    """``--deterministic``: cuDNN picks deterministic kernels (no autotuning) and torch refuses, with a warning,
    the ops that have no deterministic form; cuBLAS gets the fixed workspace that makes its GEMMs repeatable
    (read when CUDA starts, so it is set before the first CUDA call). CPU runs are deterministic already."""
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    torch.backends.cudnn.deterministic = True
    torch.backends.cudnn.benchmark = False
    torch.use_deterministic_algorithms(True, warn_only=True)


_ALLOCATOR_TUNED = None


def keep_freed_memory() -> bool:
    """Make glibc's malloc keep freed memory in the process instead of returning it to the kernel.

    A CPU training step allocates and frees many 16-64 MB activations ((S, 4B, 512) float32). glibc serves
    each one above its mmap threshold (at most 32 MB) with a fresh ``mmap`` and trims freed heap tops, so
    every step touches fresh pages: ~10^5-10^6 minor page faults per step, the kernel zeroing each page,
    which made LayerNorm/GELU/affine passes on those tensors 3-6x slower than on warm memory. Here large
    blocks come from the heap (``M_MMAP_MAX = 0``) and freed memory stays there (``M_TRIM_THRESHOLD``
    near 2 GB), so after the first steps the same pages are reused. Process-wide and idempotent; the
    resident size stays at the step's peak. A no-op (False) where glibc's ``mallopt`` is unavailable."""
    global _ALLOCATOR_TUNED
    if _ALLOCATOR_TUNED is None:
        _ALLOCATOR_TUNED = False
        if sys.platform.startswith("linux"):
            try:
                mallopt = ctypes.CDLL("libc.so.6").mallopt
                mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
                m_trim_threshold, m_mmap_max = -1, -4
                _ALLOCATOR_TUNED = bool(mallopt(m_mmap_max, 0)) and bool(mallopt(m_trim_threshold, 2**31 - 1))
            except (OSError, AttributeError):
                pass
    return _ALLOCATOR_TUNED


def cpu_has_native_bf16(cpuinfo="/proc/cpuinfo") -> bool:
    """Whether this CPU has bfloat16 instructions (AVX512-BF16 or AMX-BF16, from /proc/cpuinfo's flags); elsewhere
    (no /proc/cpuinfo) oneDNN emulates bfloat16, so False."""
    try:
        with open(cpuinfo) as f:
            flags = next((line.split(":", 1)[1].split() for line in f if line.startswith("flags")), [])
    except OSError:
        return False
    return "avx512_bf16" in flags or "amx_bf16" in flags


def bf16_is_native(device: torch.device | str = "cpu") -> bool:
    """Whether bfloat16 matmuls and convolutions run natively here (a GPU that supports it, or a CPU with
    AVX512-BF16 / AMX); elsewhere they are emulated, many times slower than fp32."""
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    return cpu_has_native_bf16()


def choose_precision(precision: str, device="cpu") -> str:
    """``precision`` as the run will train: ``"auto"`` becomes bf16 where it is native, else fp32."""
    if precision != "auto":
        return precision
    return "bf16" if bf16_is_native(device) else "fp32"


def why_precision(chosen: str, device="cpu") -> str:
    """Why ``--precision auto`` chose ``chosen`` on ``device``, for the trainer's header."""
    where = "this GPU" if torch.device(device).type == "cuda" else "this CPU"
    if chosen == "bf16":
        return f"auto: {where} runs bfloat16 natively"
    return f"auto: {where} has no native bfloat16" + ("" if where == "this GPU" else " (AVX512-BF16 or AMX)")


def warn_if_bf16_emulated(device="cpu") -> bool:
    """Print a one-line warning (and return True) where bfloat16 would be emulated."""
    if bf16_is_native(device):
        return False
    print("warning: --precision bf16: this CPU has no native bfloat16 (AVX512-BF16 or AMX), so matmuls and "
          "convolutions are emulated and slower than fp32; use --precision auto or fp32", file=sys.stderr)
    return True
