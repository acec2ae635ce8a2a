"""
Run Stable-Baselines3's own tests with ``HomomorphicSAC`` / ``HomomorphicTD3`` in place of ``SAC`` / ``TD3``.

The test files come from SB3's source distribution of the installed SB3 version (downloaded once with
``pip download stable-baselines3==<version> --no-deps --no-binary :all:`` into ``--cache``, or given with
``--sdist``); only the SAC/TD3 cases of ``FILES`` are run, the known exceptions are strict ``xfail`` (see
``sb3_plugin.py`` and the README). Usage::

    python tests/sb3_suite/run_sb3_tests.py              # our classes
    python tests/sb3_suite/run_sb3_tests.py --original   # SB3's own SAC/TD3: the baseline
    python tests/sb3_suite/run_sb3_tests.py -- -x -k cnn # extra pytest arguments after --

The exit status is pytest's (3 when the sdist cannot be found or downloaded); a summary line with the counts is
printed last (and written to ``--json``). ``SB3_SDIST`` may name the sdist instead of ``--sdist``.
"""

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

FILES = (
    "test_save_load.py",
    "test_cnn.py",
    "test_predict.py",
    "test_run.py",
    "test_deterministic.py",
    "test_train_eval_mode.py",
)
HERE = Path(__file__).resolve().parent
DEFAULT_CACHE = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "sb3_hpg" / "sb3_sdist"


def installed_sb3_version() -> str:
    import stable_baselines3

    return stable_baselines3.__version__


def find_sdist(sdist: str | None, cache: Path, version: str) -> Path:
    """The sdist archive (or an extracted sdist folder) of SB3 ``version``; downloaded into ``cache`` if needed."""
    if sdist is not None:
        path = Path(sdist)
        if not path.exists():
            raise SdistUnavailable(f"the SB3 sdist {path} does not exist")
        return path
    archive = cache / f"stable_baselines3-{version}.tar.gz"
    if not archive.exists():
        cache.mkdir(parents=True, exist_ok=True)
        command = [sys.executable, "-m", "pip", "download", f"stable-baselines3=={version}", "--no-deps"]
        command += ["--no-binary", ":all:", "-d", str(cache), "-q"]
        result = subprocess.run(command, capture_output=True, text=True)
        if result.returncode != 0 or not archive.exists():
            raise SdistUnavailable(
                f"Could not download SB3 {version}'s source distribution ({' '.join(command)}):\n{result.stderr}\n"
                "Download it by hand and pass --sdist PATH."
            )
    return archive


def extract_tests(sdist: Path, version: str, workdir: Path) -> None:
    """Copy ``FILES`` and SB3's ``pyproject.toml`` (its pytest settings) into ``workdir``."""
    wanted = [f"tests/{name}" for name in FILES] + ["pyproject.toml"]
    if sdist.is_dir():
        for name in wanted:
            (workdir / Path(name).name).write_bytes((sdist / name).read_bytes())
        return
    prefix = f"stable_baselines3-{version}/"
    with tarfile.open(sdist) as archive:
        for name in wanted:
            member = archive.extractfile(prefix + name)
            if member is None:
                raise FileNotFoundError(f"{prefix + name} not in {sdist}")
            (workdir / Path(name).name).write_bytes(member.read())


def summarize(junit_xml: Path) -> dict[str, int]:
    counts = dict(passed=0, failed=0, errors=0, skipped=0, xfailed=0)
    for case in ET.parse(junit_xml).getroot().iter("testcase"):
        tags = {child.tag: child for child in case}
        if "failure" in tags:
            counts["failed"] += 1
        elif "error" in tags:
            counts["errors"] += 1
        elif "skipped" in tags:
            kind = tags["skipped"].get("type", "")
            counts["xfailed" if kind == "pytest.xfail" else "skipped"] += 1
        else:
            counts["passed"] += 1
    return counts


class SdistUnavailable(RuntimeError):
    """SB3's source distribution could not be found or downloaded."""


def run(
    original: bool = False, sdist: str | None = None, cache: Path = DEFAULT_CACHE, pytest_args=()
) -> tuple[int, dict[str, int]]:
    """Run the selection; return pytest's exit status and the counts of the JUnit report."""
    version = installed_sb3_version()
    archive = find_sdist(sdist, cache, version)
    with tempfile.TemporaryDirectory(prefix="sb3_tests_") as tmp:
        workdir = Path(tmp)
        extract_tests(archive, version, workdir)
        junit_xml = workdir / "junit.xml"
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]))
        env["SB3_HPG_ORIGINAL"] = "1" if original else "0"
        command = [sys.executable, "-m", "pytest", "-p", "sb3_plugin", "-p", "no:cacheprovider"]
        command += ["-c", str(workdir / "pyproject.toml"), "--rootdir", str(workdir), f"--junitxml={junit_xml}"]
        command += ["-rfEsx", *pytest_args, *(str(workdir / name) for name in FILES)]
        print(f"SB3 {version} tests from {archive}, {'SB3 SAC/TD3' if original else 'HomomorphicSAC/TD3'}")
        returncode = subprocess.run(command, env=env, cwd=workdir).returncode
        counts = summarize(junit_xml) if junit_xml.exists() else {}
    return returncode, counts


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--original", action="store_true", help="run SB3's own SAC/TD3 (the baseline)")
    parser.add_argument(
        "--sdist", default=os.environ.get("SB3_SDIST"), help="SB3 sdist archive or extracted folder (default: download)"
    )
    parser.add_argument("--cache", type=Path, default=DEFAULT_CACHE, help="download folder of the sdist")
    parser.add_argument("--json", type=Path, help="write the counts and the exit status to this file")
    parser.add_argument("pytest_args", nargs="*", help="extra pytest arguments (after --)")
    args = parser.parse_args()
    try:
        returncode, counts = run(args.original, args.sdist, args.cache, args.pytest_args)
    except SdistUnavailable as e:
        print(f"sdist unavailable: {e}", file=sys.stderr)
        return 3
    print("summary:", ", ".join(f"{value} {key}" for key, value in counts.items()), f"(exit status {returncode})")
    if args.json is not None:
        args.json.write_text(json.dumps(dict(counts, returncode=returncode)))
    return returncode


if __name__ == "__main__":
    sys.exit(main())
