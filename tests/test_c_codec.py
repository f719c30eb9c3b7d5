"""The firmware's C99 codec: compiled with gcc and run against the shared vectors.

gcc is required (it is on the dev machines and on CI): without it this test fails, never skips.
"""

import pathlib
import shutil
import subprocess
import sys

import pytest

from firmware_proto.catalog import catalog

CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]
C_DIR = pathlib.Path(__file__).resolve().parents[1] / "firmware_proto" / "c"


def _gcc() -> str:
    gcc = shutil.which("gcc")
    assert gcc, "gcc not found: the C codec test needs gcc (apt-get install gcc)"
    return gcc


@pytest.fixture(scope="module")
def harness(tmp_path_factory):
    gcc = _gcc()
    c = C_DIR
    exe = tmp_path_factory.mktemp("ccodec") / "rn_vectors_test"
    sources = [c / "rn_frame.c", c / "rn_msgs.c", c / "test" / "rn_vectors_test.c", c / "test" / "rn_msgs_glue.c"]
    r = subprocess.run([gcc, *CFLAGS, f"-I{c}", f"-I{c / 'test'}", *map(str, sources), "-o", str(exe)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, f"gcc failed:\n{r.stderr}"
    return exe


def test_c_codec_passes_the_shared_vectors(harness, repo_root):
    r = subprocess.run([str(harness), str(repo_root / "firmware_proto" / "vectors")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "0 failed" in r.stdout
    assert f"protocol_version {catalog().protocol_version}" in r.stdout  # C and DBC agree


def test_c_harness_fails_on_a_wrong_vector(harness, repo_root, tmp_path):
    for name in ("crc.txt", "messages.txt", "frames.txt"):
        text = (repo_root / "firmware_proto" / "vectors" / name).read_text()
        if name == "crc.txt":
            text = text.replace("313233343536373839 29b1", "313233343536373839 29b2")
        (tmp_path / name).write_text(text)
    r = subprocess.run([str(harness), str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "crc16 differs" in r.stdout


def test_codec_builds_with_no_floating_point_and_no_malloc(tmp_path):
    # an FPU-less MCU build: the float and double types are made unusable, malloc undeclared
    flags = [*CFLAGS, "-DRN_MSGS_NO_FLOAT", "-Ddouble=forbidden_double_t", "-Dfloat=forbidden_float_t",
             "-Dmalloc=forbidden_malloc", "-Dcalloc=forbidden_calloc", f"-I{C_DIR}", "-c"]
    for src in ("rn_frame.c", "rn_msgs.c"):
        r = subprocess.run([_gcc(), *flags, str(C_DIR / src), "-o", str(tmp_path / (src + ".o"))],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, f"{src}:\n{r.stderr}"
    # and the check is real: without the guard, cantools' optional double helpers are refused
    r = subprocess.run([_gcc(), *flags[:-1], "-URN_MSGS_NO_FLOAT", "-c", str(C_DIR / "rn_msgs.c"),
                        "-o", str(tmp_path / "x.o")], capture_output=True, text=True, timeout=120)
    assert r.returncode != 0


def test_generated_c_is_up_to_date(repo_root):
    r = subprocess.run([sys.executable, "-m", "firmware_proto", "gen-c", "--check"],
                       capture_output=True, text=True, timeout=120, cwd=repo_root)
    assert r.returncode == 0, r.stderr
