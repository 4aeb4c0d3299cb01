"""Fuzzing the front door: mutated scenario files and malformed command lines.

Every case must end in exit 0 (the input happened to be valid) or exit 2 with
``swarm <command>: error: ...`` on stderr, never a traceback. The cases are
drawn from a fixed seed, so a failure names a case that can be re-run alone.
"""

from __future__ import annotations

import contextlib
import io
import random
import re
from pathlib import Path

import pytest

from swarm.app import cli
from swarm.domain.scenario import builtin_names, load_scenario

SEED = 20261215
N_FILES = 300
N_ARGV = 200
HOSTILE = [
    '""', '"x"', "[]", "[[]]", "{}", "{ a = 1 }", "true", "-1", "0", "1e308", "-1e308", "nan", "inf", "-inf", "1e-320",
    "99999999999999999999", "3.5", "[1, 2, 3]", '[["a", "b"]]', "[[0, 0], [1, 0]]", "[[0, 0], [0, 0], [0, 0]]",
    "[[0, 0], [1e9, 0], [1e9, 1e9], [0, 1e9]]", '"' + "n" * 300 + '"', '"r/1"', '"coordinator"', "2026-12-15",
]


def _mutations(text: str, rng: random.Random) -> str:
    lines = text.splitlines()
    assignments = [i for i, line in enumerate(lines) if re.match(r"^\s*[A-Za-z_]+\s*=", line)]
    op = rng.randrange(8)
    if op == 0 and assignments:  # a value replaced by a hostile one
        i = rng.choice(assignments)
        key = lines[i].split("=", 1)[0]
        lines[i] = f"{key}= {rng.choice(HOSTILE)}"
    elif not text:
        return rng.choice(HOSTILE)
    elif op == 1 and lines:  # a line dropped
        del lines[rng.randrange(len(lines))]
    elif op == 2 and assignments:  # a key repeated
        i = rng.choice(assignments)
        lines.insert(i, lines[i])
    elif op == 3:  # cut anywhere
        return text[: rng.randrange(len(text) + 1)]
    elif op == 4:  # bytes flipped
        b = bytearray(text.encode())
        for _ in range(rng.randint(1, 4)):
            b[rng.randrange(len(b))] = rng.randrange(256)
        return b.decode("utf-8", errors="replace")
    elif op == 5:  # an unknown key or table
        lines.insert(rng.randrange(len(lines) + 1), rng.choice(["speed = 3", "[extra]", "[[robots]]", "[optimizer]\nL = 4", "[sensor]\npose_noise = -1"]))
    elif op == 6 and assignments:  # a number nudged to an edge
        i = rng.choice(assignments)
        lines[i] = re.sub(r"-?\d+(\.\d+)?", lambda m: rng.choice(["0", "-0.5", "1e6", "7", "-3"]), lines[i], count=1)
    else:  # several at once
        for _ in range(3):
            text = _mutations(text, rng)
        return text
    return "\n".join(lines) + "\n"


def _run(argv: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = cli.main(argv)
        except SystemExit as exc:  # argparse's usage errors
            code = exc.code if isinstance(exc.code, int) else 2
    return code, err.getvalue()


def _assert_clean(argv: list[str], code: int, err: str) -> None:
    assert code in (0, 2), (argv, code, err)
    assert "Traceback" not in err, (argv, err)
    if code == 2:
        assert "error: " in err, (argv, err)
        if err.startswith(f"swarm {argv[0]}: error: ") and " problems:\n" not in err:
            assert len(err.strip().splitlines()) == 1, (argv, err)  # one problem: one line


@pytest.fixture(scope="module")
def mutated(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    rng = random.Random(SEED)
    d = tmp_path_factory.mktemp("fuzz")
    texts = [load_scenario(name).text for name in builtin_names()]
    out = []
    for k in range(N_FILES):
        path = d / f"case{k:03d}.toml"
        path.write_text(_mutations(rng.choice(texts), rng))
        out.append(path)
    return out


def test_mutated_scenario_files_never_trace(mutated: list[Path], tmp_path: Path) -> None:
    outcomes = {0: 0, 2: 0}
    for k, path in enumerate(mutated):
        argv = ["sim", str(path), "--algorithm", "baseline", "--iterations", "2", "--out", str(tmp_path / f"o{k}"), "--quiet"]
        code, err = _run(argv)
        _assert_clean(argv, code, err)
        if code == 2:
            assert str(path) in err or "--" in err, (path.read_text(), err)  # the message names the file (or the flag)
        outcomes[code] += 1
    assert outcomes[2] >= N_FILES // 3, outcomes  # the mutations do break most files


def _argv(rng: random.Random, tmp: Path) -> list[str]:
    junk = ["", "-", "--", "nan", "-1", "0", "1e999", "x", "../../etc/passwd", "convex;rm", "🤖", "a" * 500, str(tmp / "missing.toml")]
    command = rng.choice(["sim", "coverage", "scenarios", "replay", "report", "certs", "sim", "coverage"])
    if command == "sim":
        argv = ["sim", rng.choice(["convex", "obstacles3", *junk])]
        flags = {"--iterations": ["0", "-5", "x", "1.5", "2"], "--seed": ["x", "-1", "1e3", "3"], "--algorithm": ["nope", "cao", ""], "--bogus": ["1"]}
    elif command == "coverage":
        argv = ["coverage", rng.choice(["convex", "obstacles5", *junk])]
        flags = {"--positions": ["", ";;", "1,1", "1,1;2,2;3,3;4,4", "a,b;c,d;e,f;g,h", "1,1;2,2;3,3;4,nan", "1e999,1;2,2;3,3;4,4", "-5,-5;2,2;3,3;4,4"]}
    elif command == "scenarios":
        argv = ["scenarios"]
        flags = {"--generate": ["office", "maze", ""], "--seed": ["x", "-1", "5"], "--json": [None]}
    elif command == "replay":
        argv = ["replay", rng.choice(junk)]
        flags = {"--check": [None], "--json": [None], "--rate": ["-1", "x", "0"], "--start": ["x", "-3"]}
    elif command == "report":
        argv = ["report", rng.choice(junk)]
        flags = {"-o": [str(tmp / "f.png"), "", str(tmp / "f.xyz")]}
    else:
        argv = ["certs", str(tmp / f"c{rng.randrange(10**6)}")]
        flags = {"--robots": ["", ",", "r/1", "ca", "r1,r1", "coordinator", "🤖"], "--days": ["0", "-1", "x", "100000000"]}
    for flag in rng.sample(sorted(flags), k=rng.randint(0, len(flags))):
        value = rng.choice(flags[flag])
        argv += [flag] if value is None else [flag, value]
    if command == "sim":
        if "--iterations" not in argv:
            argv += ["--iterations", "2"]  # keep a valid sim short
        argv += ["--algorithm", "baseline"] if "--algorithm" not in argv else []
        argv += ["--out", str(tmp / f"s{rng.randrange(10**9)}"), "--quiet"]
    return argv


def test_malformed_command_lines_never_trace(tmp_path: Path) -> None:
    rng = random.Random(SEED + 1)
    codes = {0: 0, 2: 0}
    for _ in range(N_ARGV):
        argv = _argv(rng, tmp_path)
        code, err = _run(argv)
        _assert_clean(argv, code, err)
        codes[code] += 1
    assert codes[2] >= N_ARGV // 2, codes
