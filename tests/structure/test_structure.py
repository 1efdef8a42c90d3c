"""Acceptance: no file in src/ over 600 lines; no run of more than 10 identical or same-shape
lines in two places of src/; every exception class defined in errors.py under SpmError; no
matplotlib.use() in the library; tests mirror src/ and call no private API."""

from __future__ import annotations

import ast
import io
import re
import tokenize
from pathlib import Path

import spmctl.errors as errors

ROOT = Path(__file__).resolve().parents[2]
SRC = ROOT / "src" / "spmctl"
TESTS = ROOT / "tests"
MAX_LINES = 600
MAX_RUN = 10


def _sources():
    return sorted(SRC.rglob("*.py"))


def test_no_file_in_src_is_over_600_lines():
    long = {str(p.relative_to(ROOT)): n for p in _sources()
            if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, f"files over {MAX_LINES} lines: {long}"


def _normalised_lines(path: Path) -> list[tuple[int, str]]:
    """(line number, shape) of each code line: names -> N, numbers -> 0, strings -> S, comments
    and docstring-only lines dropped, blank lines skipped."""
    out: dict[int, list[str]] = {}
    try:
        tokens = list(tokenize.generate_tokens(io.StringIO(path.read_text()).readline))
    except (tokenize.TokenError, SyntaxError):
        return []
    for tok in tokens:
        if tok.type in (tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT,
                        tokenize.DEDENT, tokenize.ENDMARKER):
            continue
        if tok.type == tokenize.NAME and tok.string not in _KEYWORDS:
            text = "N"
        elif tok.type == tokenize.NUMBER:
            text = "0"
        elif tok.type == tokenize.STRING:
            text = "S"
        else:
            text = tok.string
        out.setdefault(tok.start[0], []).append(text)
    lines = [(n, " ".join(parts)) for n, parts in sorted(out.items())]
    # a line that is only a string (docstrings, continued text) or only settings data
    # (``name=value`` arguments with literal values, as in the hardware presets) carries no logic
    return [(n, s) for n, s in lines if s != "S" and not _DATA.fullmatch(s)]


_DATA = re.compile(r"(N = -? ?0( [*/] (N|0))?( ,)? ?)+|N = N \( -? ?0 \) ,?")


_KEYWORDS = {"def", "class", "return", "if", "elif", "else", "for", "while", "in", "not", "and",
             "or", "is", "None", "True", "False", "import", "from", "as", "with", "try",
             "except", "finally", "raise", "lambda", "yield", "pass", "break", "continue",
             "self", "assert", "global", "del"}


def _skipped_lines(path: Path) -> set[int]:
    """Lines of import statements and ``__all__`` lists: names, not logic."""
    skip: set[int] = set()
    try:
        tree = ast.parse(path.read_text())
    except SyntaxError:
        return skip
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)) or (
                isinstance(node, ast.Assign)
                and any(isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets)):
            skip.update(range(node.lineno, node.end_lineno + 1))
    return skip


def duplicate_runs(files, min_run: int = MAX_RUN + 1):
    """Pairs of places sharing ``min_run`` consecutive identical normalised lines: a list of
    (file a, line a, file b, line b). Imports and ``__all__`` lists are not logic and skipped."""
    seqs = {}
    for p in files:
        skip = _skipped_lines(p)
        seqs[p] = [(n, s) for n, s in _normalised_lines(p) if n not in skip]
    index: dict[tuple, list] = {}
    for p, lines in seqs.items():
        for i in range(len(lines) - min_run + 1):
            key = tuple(s for _, s in lines[i:i + min_run])
            index.setdefault(key, []).append((p, lines[i][0]))
    found = []
    for places in index.values():
        if len(places) > 1:
            (pa, la), (pb, lb) = places[0], places[1]
            if pa != pb or abs(la - lb) >= min_run:
                found.append((pa, la, pb, lb))
    return found


def test_the_duplicate_finder_finds_a_copy(tmp_path):
    body = "\n".join(f"    x{i} = compute(a, {i}) + other(b)" for i in range(12))
    (tmp_path / "a.py").write_text(f"def f(a, b):\n{body}\n    return x0\n")
    (tmp_path / "b.py").write_text(f"def g(c, d):\n{body.replace('a,', 'c,')}\n    return x1\n")
    (tmp_path / "c.py").write_text("def h():\n    return 1\n")
    found = duplicate_runs(sorted(tmp_path.glob("*.py")))
    assert found and {Path(found[0][0]).name, Path(found[0][2]).name} == {"a.py", "b.py"}


def test_no_helper_is_defined_twice():
    found = duplicate_runs(_sources())
    pretty = sorted({f"{Path(a).relative_to(ROOT)}:{la} ~ {Path(b).relative_to(ROOT)}:{lb}"
                     for a, la, b, lb in found})
    assert not pretty, f"runs of more than {MAX_RUN} same-shape lines in two places: {pretty}"


def test_every_exception_lives_in_errors_py_under_spm_error():
    stray = []
    for p in _sources():
        if p.name == "errors.py" and p.parent == SRC:
            continue
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
                bases = {ast.unparse(b).split(".")[-1] for b in node.bases}
                if any(b.endswith(("Error", "Exception")) or b in ("LinkLost",)
                       for b in bases):
                    stray.append(f"{p.relative_to(ROOT)}: {node.name}")
    assert not stray, f"exception classes outside errors.py: {stray}"
    for name in dir(errors):
        obj = getattr(errors, name)
        if isinstance(obj, type) and issubclass(obj, BaseException) \
                and obj.__module__ == errors.__name__:
            # the one exception: errors.Interrupted, a stop signal, is a KeyboardInterrupt so
            # that no ``except Exception``/``except SpmError`` swallows it (the device stops)
            assert issubclass(obj, errors.SpmError) or obj is errors.Interrupted, name


def test_the_library_never_picks_a_plotting_backend():
    bad = [str(p.relative_to(ROOT)) for p in _sources()
           if re.search(r"matplotlib\.use\(|\bmpl\.use\(|pyplot\.switch_backend", p.read_text())]
    assert not bad, f"matplotlib.use() in the library: {bad}"


def test_tests_mirror_src_and_call_no_private_api():
    packages = {p.name for p in SRC.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    modules = {p.stem for p in SRC.glob("*.py")}
    misplaced, private = [], []
    for p in TESTS.rglob("test_*.py"):
        rel = p.relative_to(TESTS)
        if p == Path(__file__).resolve():
            continue
        if len(rel.parts) > 1 and rel.parts[0] not in packages | modules | {"structure", "cli"}:
            misplaced.append(str(rel))
        text = p.read_text()
        if re.search(r"import[^\n]*\b_register\b|\bapp\._register\(", text):
            private.append(str(rel))
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("spmctl") \
                    and any(a.name.startswith("_") for a in node.names):
                private.append(f"{rel}: from {node.module} import "
                               f"{', '.join(a.name for a in node.names)}")
    flat = sorted(p.name for p in TESTS.glob("test_*.py"))
    assert not flat, f"tests outside a folder mirroring src/spmctl: {flat}"
    assert not misplaced, f"test folders that mirror nothing in src/spmctl: {misplaced}"
    assert not private, f"tests using spmctl's private API: {private}"
