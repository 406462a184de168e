"""What the benchmarks print about the machine they ran on (shared by the scripts)."""

import contextlib
import os
import platform
import sys


def log(msg=""):
    print(msg, flush=True)


def cpu_model():
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def load_average():
    try:
        return "%.2f %.2f %.2f" % os.getloadavg()
    except OSError:
        return "?"


@contextlib.contextmanager
def quiet_stdout(enabled=True):
    """Blender's render log goes straight to file descriptor 1: send it to /dev/null
    while ``enabled`` (the scripts' --verbose turns it off)."""
    if not enabled:
        yield
        return
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def parse_sizes(text):
    """``"960x720,1920x1080"`` -> [(960, 720), (1920, 1080)]."""
    out = []
    for item in text.split(","):
        w, h = item.lower().split("x")
        out.append((int(w), int(h)))
    return out
