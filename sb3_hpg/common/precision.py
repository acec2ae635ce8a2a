"""Mixed precision of the gradient steps (``mixed_precision="bf16"``): hardware checks and the autocast context."""

import contextlib
from pathlib import Path

import torch as th

#: the accepted values of the algorithms' ``mixed_precision`` argument
MIXED_PRECISION_MODES = (None, "bf16")

#: CPU flags (``/proc/cpuinfo``) of the instructions that make bf16 matrix products fast on x86
CPU_BF16_FLAGS = ("amx_bf16", "avx512_bf16")


def cpu_flags() -> set[str]:
    """The CPU's feature flags as Linux reports them (empty where ``/proc/cpuinfo`` does not exist)."""
    path = Path("/proc/cpuinfo")
    if not path.exists():
        return set()
    for line in path.read_text().splitlines():
        if line.startswith("flags"):
            return set(line.split(":", 1)[1].split())
    return set()


def check_mixed_precision(mode: str | None, device: th.device) -> None:
    """
    Raise ``ValueError`` if ``mode`` is not a supported mixed-precision mode, or if the hardware of ``device``
    cannot run it fast: bf16 on a CPU needs AVX512-BF16 or AMX-BF16 (Intel Sapphire Rapids and later, AMD Zen 4)
    and oneDNN; on CUDA it needs a GPU with native bf16 (compute capability >= 8.0). Without them autocast
    would run, only slower than fp32: that is refused rather than done silently.
    """
    if mode not in MIXED_PRECISION_MODES:
        raise ValueError(f"mixed_precision must be one of {MIXED_PRECISION_MODES}, got {mode!r}")
    if mode is None:
        return
    hint = "Use mixed_precision=None (fp32); a saved model loads in fp32 with custom_objects={'mixed_precision': None}."
    if device.type == "cuda":
        if not th.cuda.is_bf16_supported(including_emulation=False):
            name = th.cuda.get_device_name(device)
            capability = ".".join(map(str, th.cuda.get_device_capability(device)))
            raise ValueError(
                f"mixed_precision='bf16' needs a CUDA GPU with native bf16 (compute capability >= 8.0); "
                f"detected {name} (compute capability {capability}). {hint}"
            )
        return
    if device.type == "cpu":
        flags = cpu_flags()
        found = sorted(flags.intersection(CPU_BF16_FLAGS))
        if not found or not th.backends.mkldnn.is_available():
            raise ValueError(
                "mixed_precision='bf16' on the CPU needs bf16 matrix instructions (CPU flags "
                f"{' or '.join(CPU_BF16_FLAGS)}) and oneDNN; detected bf16 flags: {found or 'none'}, "
                f"oneDNN available: {th.backends.mkldnn.is_available()}. {hint}"
            )
        return
    raise ValueError(f"mixed_precision='bf16' supports the cpu and cuda devices, got {device}. {hint}")


def autocast(mode: str | None, device: th.device) -> contextlib.AbstractContextManager:
    """``torch.autocast`` in bf16 for ``mode="bf16"``, a no-op context for ``None``."""
    if mode is None:
        return contextlib.nullcontext()
    return th.autocast(device_type=device.type, dtype=th.bfloat16)
