"""
The documentation (README.md and the Sphinx site in docs/) as a user meets it:

- the site builds with warnings as errors (``sphinx-build -W -b html``; this also resolves every ``:doc:`` /
  ``:ref:`` link, image and autodoc target, and the generated option, environment and command tables); the build runs
  in its own process beside the examples' process (two cores: the pair takes the longer one's time);
- the environment table's committed spaces (``docs/_ext/env_table.json``) hold exactly the registered ids (cheap:
  no env is built); ``-m slow``: they are what the built envs say (every env built, ~15 s);
- every Python example in README.md and docs/ runs: each ```` ```python ```` block of a Markdown file and each
  ``.. code-block:: python`` block of a page, in a fresh namespace, in a temporary folder, one subprocess for all.
  **Marker:** every ``.learn(N)`` / ``.learn(total_timesteps=N)`` with a literal N is run with N = ``TINY_STEPS``
  and every literal ``learning_starts=N`` with N = ``TINY_STEPS // 2`` (so that such an example still makes
  ``TINY_STEPS // 2`` gradient steps): write examples with the real numbers as literals and they stay cheap here;
- README.md stays within 150 lines and holds the two commands verbatim;
- relative links of the Markdown files point to files (and headings) that exist, and every "file -- function"
  citation of the pages' implementation details names a file and a definition that exist;
- no page names work items, the specification outside the repository, machines' load or local paths.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
README = ROOT / "README.md"
TINY_STEPS = 16
MAX_README_LINES = 150
README_COMMANDS = (
    'python3 -m pip install -q "torch==2.13.0" -e ".[suite]" && python3 -m sb3_hpg.demo',
    'python3 -m pip install -q "torch==2.13.0" -e ".[tests]" && python3 -m pytest',
)
#: what no page may say: work-item numbers, the specification outside the repository, machines' load, local paths
FORBIDDEN = (
    r"\bissues?\s+#?\d+",
    r"\bwork items?\b",
    r"\bitems?\s+\d+(\s*[\u2013-]\s*\d+)?\b",
    r"\bSPEC\b",
    r"\.\./shared",
    r"/work/",
    r"\bload average\b",
    r"\bmachine'?s? load\b",
    r"\bother engineers?\b",
    r"\botherwise idle\b",
    r"\bbeside (two|three|four|five|six|\d+) (other )?(training )?runs\b",
    r"\bsessions? \d+\b",
)


def doc_files() -> list[Path]:
    pages = sorted(p for p in DOCS.rglob("*") if p.suffix in (".rst", ".md") and "_build" not in p.parts)
    return [README, *pages]


def python_blocks(path: Path) -> list[tuple[int, str]]:
    """(line number, source) of every Python example of a Markdown or reST file."""
    text = path.read_text()
    blocks = []
    if path.suffix == ".md":
        for match in re.finditer(r"^```python\n(.*?)^```", text, flags=re.S | re.M):
            blocks.append((text[: match.start()].count("\n") + 2, match.group(1)))
        return blocks
    lines = text.splitlines()
    for number, line in enumerate(lines):
        match = re.match(r"^(\s*)\.\. code-block:: python\s*$", line)
        if not match:
            continue
        indent = len(match.group(1))
        body: list[str] = []
        for following in lines[number + 1 :]:
            if following.strip() and len(following) - len(following.lstrip()) <= indent:
                break
            body.append(following)
        blocks.append((number + 2, textwrap.dedent("\n".join(body)).strip("\n") + "\n"))
    return blocks


def shorten(source: str) -> str:
    """The marker: every literal step count of ``.learn(...)`` becomes ``TINY_STEPS``, every literal
    ``learning_starts`` ``TINY_STEPS // 2``."""
    source = re.sub(r"\.learn\(\s*(total_timesteps\s*=\s*)?[0-9][0-9_]*", rf".learn(\g<1>{TINY_STEPS}", source)
    return re.sub(r"\blearning_starts\s*=\s*[0-9][0-9_]*", f"learning_starts={TINY_STEPS // 2}", source)


def test_shorten_replaces_every_literal_step_count() -> None:
    source = (
        "M(learning_starts=1_000)\nm.learn(100_000)\nm.learn(total_timesteps=5000, progress_bar=True)\nm.learn(n)\n"
    )
    assert shorten(source) == (
        f"M(learning_starts={TINY_STEPS // 2})\nm.learn({TINY_STEPS})\n"
        f"m.learn(total_timesteps={TINY_STEPS}, progress_bar=True)\nm.learn(n)\n"
    )


def test_readme_is_short_and_holds_the_two_commands() -> None:
    lines = README.read_text().splitlines()
    assert len(lines) <= MAX_README_LINES, f"README.md has {len(lines)} lines (at most {MAX_README_LINES})"
    text = "\n".join(lines)
    for command in README_COMMANDS:
        assert command in text, f"README.md lacks the command {command!r}"


def test_cost_figures_come_from_one_source() -> None:
    """The README quotes the figures of docs/_ext/figures.py (computed from benchmarks/results); the Sphinx pages use
    its substitutions, so no page keeps a hand-written copy of them."""
    sys.path.insert(0, str(ROOT / "docs" / "_ext"))
    try:
        import figures
    finally:
        sys.path.remove(str(ROOT / "docs" / "_ext"))
    text = README.read_text()
    for quote in figures.readme_quotes():
        assert quote in text, f"README.md does not quote {quote!r} (docs/_ext/figures.py)"
    for page in sorted((ROOT / "docs").rglob("*.rst")):
        for stale in ("1.19 frames/s", "~230 h", "~45 hours", "16--18 hours"):
            assert stale not in page.read_text(), f"{page.relative_to(ROOT)} keeps a hand-written figure {stale!r}"


def test_every_lab_notebook_section_has_a_status() -> None:
    """benchmarks/RESULTS.md: a summary first, and under every ``##`` heading a current / superseded mark."""
    lines = (ROOT / "benchmarks" / "RESULTS.md").read_text().splitlines()
    headings = [number for number, line in enumerate(lines) if line.startswith("## ")]
    assert headings and lines[headings[0]].startswith("## Summary"), "RESULTS.md must open with its summary"
    missing = []
    for number in headings:
        following = next((line for line in lines[number + 1 :] if line.strip()), "")
        if not re.match(r"^\*\*Status: (current|superseded)", following):
            missing.append(lines[number])
    assert not missing, "sections without a status line:\n" + "\n".join(missing)


def test_no_page_refers_to_work_items_load_or_outside_files() -> None:
    problems = []
    for path in doc_files():
        for number, line in enumerate(path.read_text().splitlines(), 1):
            for pattern in FORBIDDEN:
                if re.search(pattern, line, flags=re.I):
                    problems.append(f"{path.relative_to(ROOT)}:{number}: {pattern!r} in {line.strip()!r}")
    assert not problems, "\n".join(problems)


def _markdown_anchors(path: Path) -> set[str]:
    anchors = set()
    for line in path.read_text().splitlines():
        if line.startswith("#"):
            title = line.lstrip("#").strip().lower()
            anchors.add(re.sub(r"[^\w\- ]", "", title).replace(" ", "-"))
    return anchors


def test_relative_links_resolve() -> None:
    problems = []
    for path in doc_files():
        if path.suffix != ".md":
            continue
        text = re.sub(r"^```.*?^```", "", path.read_text(), flags=re.S | re.M)
        for target in re.findall(r"\]\(([^)\s]+)\)", text):
            if re.match(r"^[a-z]+:", target):
                continue
            file_part, _, anchor = target.partition("#")
            linked = (path.parent / file_part).resolve() if file_part else path
            if not linked.exists():
                problems.append(f"{path.relative_to(ROOT)}: {target} (no such file)")
            elif anchor and linked.suffix == ".md" and anchor not in _markdown_anchors(linked):
                problems.append(f"{path.relative_to(ROOT)}: {target} (no such heading)")
    assert not problems, "\n".join(problems)


def test_cited_implementation_functions_exist() -> None:
    citation = re.compile(r"``(sb3_hpg/[\w/]+\.py)``\s+--\s+``([\w.]+)``")
    problems, count = [], 0
    for path in doc_files():
        for source, name in citation.findall(path.read_text()):
            count += 1
            file = ROOT / source
            if not file.exists():
                problems.append(f"{path.relative_to(ROOT)}: {source} does not exist")
                continue
            code = file.read_text()
            for part in name.split("."):
                if not re.search(rf"^\s*(class|def)\s+{re.escape(part)}\b", code, flags=re.M):
                    problems.append(f"{path.relative_to(ROOT)}: {source} defines no {part!r} (cited as {name})")
    assert count >= 20, f"only {count} citations found: the pattern no longer matches the pages"
    assert not problems, "\n".join(problems)


RUNNER = r"""
import json, os, sys, traceback
blocks = json.load(open(sys.argv[1]))
failures = []
for where, source in blocks:
    namespace = {"__name__": "__main__"}
    try:
        exec(compile(source, where, "exec"), namespace)
    except BaseException:
        failures.append(where + "\n" + traceback.format_exc(limit=4))
print(json.dumps(failures), file=open(sys.argv[2], "w"))
"""


def _env() -> dict[str, str]:
    return {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "OMP_NUM_THREADS": "1"}


class SphinxBuild:
    """``sphinx-build -W --keep-going -b html`` of docs/, started at once in its own process; :meth:`wait` its
    exit status and stderr."""

    def __init__(self, folder: Path) -> None:
        self.html = folder / "html"
        self._stderr = folder / "stderr.txt"
        command = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", "-d"]
        command += [str(folder / "doctrees"), str(DOCS), str(self.html)]
        with self._stderr.open("w") as stderr:
            self._process = subprocess.Popen(
                command, cwd=ROOT, env=_env(), stdout=subprocess.DEVNULL, stderr=stderr, text=True
            )

    def wait(self, timeout: float = 600) -> tuple[int, str]:
        returncode = self._process.wait(timeout=timeout)
        return returncode, self._stderr.read_text()

    def stop(self) -> None:
        if self._process.poll() is None:
            self._process.kill()
            self._process.wait()


@pytest.fixture(scope="module")
def sphinx_build(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SphinxBuild]:
    build = SphinxBuild(tmp_path_factory.mktemp("sphinx"))
    yield build
    build.stop()


def _hpg_docs():
    sys.path.insert(0, str(DOCS / "_ext"))
    try:
        import hpg_docs
    finally:
        sys.path.remove(str(DOCS / "_ext"))
    return hpg_docs


def test_env_table_holds_the_registered_ids() -> None:
    """The committed spaces of the environment page: one entry per registered id, in the writer's format."""
    hpg_docs = _hpg_docs()
    spaces = hpg_docs.read_env_table()
    assert not hpg_docs.env_table_mismatch(spaces, hpg_docs.registered_ids())
    assert hpg_docs.ENV_TABLE.read_text() == hpg_docs.env_table_text(spaces), f"run {hpg_docs.WRITE_COMMAND}"
    assert all(set(entry) == {"observation", "action"} for entry in spaces.values())


@pytest.mark.slow
def test_env_table_matches_the_built_envs() -> None:
    """Every registered env built: its spaces are the committed ones."""
    result = subprocess.run(
        [sys.executable, str(DOCS / "_ext" / "hpg_docs.py"), "--check-env-table"],
        cwd=ROOT,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-4000:]


def test_every_python_example_runs(tmp_path: Path, sphinx_build: SphinxBuild) -> None:
    """(``sphinx_build``: the site builds in its own process meanwhile; ``test_sphinx_builds_without_warnings`` reads
    its result.)"""
    import json

    blocks = []
    for path in doc_files():
        for line, source in python_blocks(path):
            blocks.append((f"{path.relative_to(ROOT)}:{line}", shorten(source)))
    assert len(blocks) >= 10, f"only {len(blocks)} Python examples found"
    (tmp_path / "blocks.json").write_text(json.dumps(blocks))
    (tmp_path / "runner.py").write_text(RUNNER)
    result = subprocess.run(
        [sys.executable, "runner.py", "blocks.json", "failures.json"],
        cwd=tmp_path,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-4000:]
    failures = json.loads((tmp_path / "failures.json").read_text())
    assert not failures, "\n\n".join(failures)


def test_sphinx_builds_without_warnings(sphinx_build: SphinxBuild) -> None:
    returncode, stderr = sphinx_build.wait()
    warnings = "\n".join(line for line in stderr.splitlines() if "WARNING" in line or "ERROR" in line)
    assert returncode == 0, warnings or stderr[-4000:]
    html_dir = sphinx_build.html
    assert (html_dir / "environments.html").exists()
    html = (html_dir / "environments.html").read_text()
    assert "DMC-cartpole-swingup-pixels-v0" in html and "MountainCar3D-v0" in html
    options = (html_dir / "modules" / "hpg_sac.html").read_text()
    for option in ("lifting_coef", "abstract_side", "lax_loss_coef", "abstract_action_dim", "learning_rate"):
        assert option in options, f"the HomomorphicSAC page lacks its option {option}"
