"""The README's Python snippet runs verbatim (in an empty folder, no ../shared); ``meshret --help`` and
the parser import no torch (cold start)."""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def readme_python_block() -> str:
    text = (ROOT / "README.md").read_text()
    section = text[text.index("\n## Python\n"):]
    m = re.search(r"```python\n(.*?)```", section, re.S)
    assert m, "README.md: no python block under '## Python'"
    return m.group(1)


def test_readme_snippet_runs_verbatim(tmp_path, monkeypatch, capsys):
    import meshret

    monkeypatch.chdir(tmp_path)
    code = readme_python_block()
    assert "../shared" not in code
    exec(compile(code, "README.md", "exec"), {"__name__": "__readme__"})
    out = tmp_path / "out.glb"
    assert out.is_file() and out.stat().st_size > 1000
    ch = meshret.load_character(out)
    assert ch.num_vertices > 1000
    assert "wrote out.glb" in capsys.readouterr().out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.glb"]  # nothing else left behind


def test_help_and_parser_import_no_torch():
    probe = ("import sys, io, contextlib\n"
             "from meshret.cli.main import build_parser, main\n"
             "build_parser()\n"
             "with contextlib.redirect_stdout(io.StringIO()):\n"
             "    try:\n"
             "        main(['--help'])\n"
             "    except SystemExit:\n"
             "        pass\n"
             "heavy = sorted(m for m in ('torch', 'lightning', 'numpy', 'scipy', 'trimesh') if m in sys.modules)\n"
             "print(','.join(heavy))\n")
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == ""
