"""What machine a benchmark ran on: the CPU model, its vector flags and the load.

Every benchmark puts :func:`machine` into its JSON, so that a figure is read beside the CPU
it was measured on (a code-generation hint that helps on one model can hurt on another).
"""

import os
import platform
import re
from pathlib import Path

#: CPU flags that decide what the compiled kernels can use.
VECTOR_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512dq", "avx512vl", "neon", "asimd")


def machine():
    """``{"cpu", "flags", "cores", "load", "python"}`` of this machine."""
    model, flags = platform.processor() or platform.machine(), set()
    info = Path("/proc/cpuinfo")
    if info.is_file():
        text = info.read_text(errors="replace")
        found = re.search(r"^model name\s*:\s*(.+)$", text, flags=re.M)
        if found:
            model = found.group(1).strip()
        line = re.search(r"^(?:flags|Features)\s*:\s*(.+)$", text, flags=re.M)
        if line:
            flags = set(line.group(1).split())
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    return {"cpu": model, "flags": [f for f in VECTOR_FLAGS if f in flags],
            "cores": os.cpu_count(), "load": load, "python": platform.python_version()}
