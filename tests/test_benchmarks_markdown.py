"""The BENCHMARKS.md generator of ``benchmarks/run.py``: rows in, tables out (no benchmark is run or timed)."""

import importlib.util
import math
import pathlib
import re

import pytest

from benchmarks import run as bench_run
from benchmarks.run import Row

ROOT = pathlib.Path(__file__).resolve().parents[1]
CPU = "CPU, 2 cores (x86_64)"
GPU = "1 x NVIDIA H100 80GB HBM3"
OLD = "2026-01-01, aaaaaaa, jax 0.1"
NEW = "2026-02-02, bbbbbbb, jax 0.2"


def _rows(*specs):
    return [Row(name, value, unit, goal, fn) for name, value, unit, goal, fn in specs]


def _table(text, title):
    return bench_run.parse_tables(text)[title]


def test_markdown_rows_cells_and_command():
    rows = _rows(
        ("quad_step_throughput", 1234567.0, "steps/s", "", "bench_quad_step_throughput"),
        ("bench_mc_sls", math.nan, "error", "", "bench_mc_sls"),  # a failed benchmark: not recorded
    )
    cells = bench_run.markdown_rows(rows, " --set mc_batch=8", when=NEW)
    assert list(cells) == ["quad_step_throughput"]
    assert cells["quad_step_throughput"] == [
        "`quad_step_throughput`",
        "1.235e+06",
        "steps/s",
        "",
        NEW,
        "`python benchmarks/run.py bench_quad_step_throughput --set mc_batch=8`",
    ]


def test_filters_substring_or_one_exact_name():
    sel = bench_run.selected
    assert sel([], "bench_studies", "bench_mc_sls_cpu_scaling")
    assert sel(["mc_sls"], "bench_studies", "bench_mc_sls_cpu_scaling")
    assert sel(["studies"], "bench_studies", "bench_mc_sls_cpu_scaling")
    assert not sel(["qsf"], "bench_studies", "bench_mc_sls")
    assert sel(["bench_mc_sls"], "bench_studies", "bench_mc_sls")
    assert not sel(["bench_mc_sls"], "bench_studies", "bench_mc_sls_cpu_scaling")
    assert sel(["bench_studies"], "bench_studies", "bench_mc_sls_cpu_scaling")
    assert sel(["quad", "bench_mc_sls"], "bench_quad", "bench_quad_step_throughput")


def test_run_gives_each_function_the_runs_float64_setting(tmp_path):
    import jax

    (tmp_path / "bench_a.py").write_text(
        "import jax\n\ndef bench_a_f64():\n    jax.config.update('jax_enable_x64', True)\n"
        "    return [('a_x64', float(jax.config.jax_enable_x64), 'flag')]\n"
    )
    (tmp_path / "bench_b.py").write_text(
        "import jax\nGOALS = {'b_x64': '0: float32'}\n\ndef bench_b_f32():\n"
        "    return [('b_x64', float(jax.config.jax_enable_x64), 'flag')]\n\n"
        "def bench_b_fails():\n    raise RuntimeError('broken')\n"
    )
    (tmp_path / "bench_c.py").write_text("raise ImportError('a module that does not load')\n")
    before = jax.config.jax_enable_x64
    lines = []
    rows, failed, goals = bench_run.run([], emit=lines.append, directory=tmp_path)
    assert jax.config.jax_enable_x64 == before
    by_name = {r.name: r for r in rows}
    assert by_name["a_x64"].value == 1.0
    assert by_name["b_x64"].value == float(before)  # not left in float64 by bench_a
    assert by_name["b_x64"].goal == "0: float32" and by_name["b_x64"].function == "bench_b_f32"
    assert by_name["bench_b_fails"].unit == "error"
    assert failed == 2  # bench_b_fails and bench_c
    assert "bench_c nan error" in lines and "bench_b_fails nan error" in lines
    assert [ln.split(":")[0] for ln in lines if ln.startswith("#")] == ["# bench_a", "# bench_b"]
    assert {"b_x64": "0: float32"} in goals
    rows, _, _ = bench_run.run(["bench_b_f32"], emit=lines.append, directory=tmp_path)
    assert [r.name for r in rows] == ["b_x64"]


def test_stamp_is_date_commit_jax():
    assert re.fullmatch(r"\d{4}-\d\d-\d\d, \S+, jax \S+", bench_run.stamp())


def test_whole_file_header_tables_gpu_line_and_renamed(tmp_path):
    path = tmp_path / "BENCHMARKS.md"
    rows = _rows(
        ("b_row", 2.0, "s", "<= 3 s", "bench_b"),
        ("a_row", 1.0, "x | y", "", "bench_a"),  # a bar in a cell must not split it
    )
    text = bench_run.update_markdown(path, CPU, bench_run.markdown_rows(rows, when=NEW), when=NEW)
    assert path.read_text() == text
    assert text.startswith("# Benchmarks\n\nWritten " + NEW + " ")
    lines = text.splitlines()
    i = lines.index(f"## {CPU}")
    assert lines[i + 2] == "| benchmark | value | unit | goal or anchor | measured | command |"
    assert lines[i + 3] == "|---|---|---|---|---|---|"
    assert lines[i + 4].startswith("| `a_row` | 1 | x \\| y |  | " + NEW)  # sorted by name
    assert lines[i + 5] == f"| `b_row` | 2 | s | <= 3 s | {NEW} | `python benchmarks/run.py bench_b` |"
    j = lines.index("## GPU")
    assert j > i
    assert lines[j + 2].startswith("Not measured on a GPU at this commit")
    assert "(docs/results/ch6_authors.md)" in lines[j + 2]
    assert (ROOT / "docs/results/ch6_authors.md").exists()
    table = _table(text, CPU)
    assert table["a_row"][2] == "x \\| y"
    renamed = text[text.index("## Renamed benchmarks") :]
    for r in bench_run.RENAMED:
        assert f"| `{r.old}` | {f'`{r.new}`' if r.new else 'none'} | {r.since} |" in renamed
    for r in bench_run.REDEFINED:
        assert f"| `{r.old}` | {r.since} |" in renamed


def test_rows_measured_now_replace_only_their_names(tmp_path):
    path = tmp_path / "BENCHMARKS.md"
    first = _rows(("a_row", 1.0, "s", "", "bench_a"), ("b_row", 2.0, "s", "", "bench_b"))
    bench_run.update_markdown(path, CPU, bench_run.markdown_rows(first, when=OLD), when=OLD)
    gpu = _rows(("a_row", 0.5, "s", "", "bench_a"))
    bench_run.update_markdown(path, GPU, bench_run.markdown_rows(gpu, when=OLD), when=OLD)
    # a filtered run measures a_row only
    again = _rows(("a_row", 1.5, "s", "", "bench_a"))
    text = bench_run.update_markdown(path, CPU, bench_run.markdown_rows(again, when=NEW), when=NEW)
    cpu, gpu_t = _table(text, CPU), _table(text, GPU)
    assert cpu["a_row"][1:5:3] == ["1.5", NEW]
    assert cpu["b_row"][1:5:3] == ["2", OLD]
    assert gpu_t["a_row"][1:5:3] == ["0.5", OLD]  # another device's table is left as it was
    assert "## GPU\n" not in text  # a GPU table exists: no "not measured" section
    assert text.index(f"## {CPU}") < text.index(f"## {GPU}")
    assert text.startswith(f"# Benchmarks\n\nWritten {NEW} ")


def test_rewrite_keeps_rows_and_refreshes_goals(tmp_path):
    path = tmp_path / "BENCHMARKS.md"
    rows = _rows(("a_row", 1.0, "s", "old goal", "bench_a"), ("b_row", 2.0, "s", "kept goal", "bench_b"))
    first = bench_run.update_markdown(path, CPU, bench_run.markdown_rows(rows, when=OLD), when=OLD)
    text = bench_run.update_markdown(path, None, {}, goals=[{}, {"a_row": "new goal"}], when=NEW)
    before, after = _table(first, CPU), _table(text, CPU)
    assert after["a_row"] == before["a_row"][:3] + ["new goal"] + before["a_row"][4:]
    assert after["b_row"] == before["b_row"]
    assert bench_run.update_markdown(path, None, {}, goals=[{"a_row": "new goal"}], when=NEW) == text


def test_old_name_dropped_once_its_new_name_has_a_row(tmp_path):
    path = tmp_path / "BENCHMARKS.md"
    r = next(r for r in bench_run.RENAMED if r.new)
    old = _rows((r.old, 1.0, "s", "", "bench_x"))
    text = bench_run.update_markdown(path, CPU, bench_run.markdown_rows(old, when=OLD), when=OLD)
    assert r.old in _table(text, CPU)  # no new row yet: the old measurement stays
    new = _rows((r.new, 2.0, "s", "", "bench_x"))
    text = bench_run.update_markdown(path, CPU, bench_run.markdown_rows(new, when=NEW), when=NEW)
    assert r.new in _table(text, CPU)
    assert f"| `{r.old}` | 1 |" not in text


def test_renamed_names_are_printed_no_more():
    sources = "".join(p.read_text() for p in (ROOT / "benchmarks").glob("bench_*.py"))
    for r in bench_run.RENAMED:
        assert f'"{r.old}"' not in sources, r.old
        assert r.old != r.new and re.fullmatch(r"[0-9a-f]{7}", r.since)
    for r in bench_run.REDEFINED:  # still printed under its name
        assert r.old == r.new and re.fullmatch(r"[0-9a-f]{7}", r.since)
        assert f'"{r.old}' in sources or f'name = "{r.old}"' in sources, r.old


def test_ch6_authors_goals_compare_with_the_authors_rate():
    spec = importlib.util.spec_from_file_location("bench_ch6_authors", ROOT / "benchmarks/bench_ch6_authors.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    for name in ("agent_steps_per_s", "physics_steps_per_s", "epoch_s", "speedup_vs_authors"):
        assert "~90 steps/s" in mod.GOALS[f"ch6_authors_{name}"]


@pytest.mark.parametrize("argv", [["--markdown", "X.md", "--quick"], ["--rewrite", "X.md", "quad"]])
def test_measurement_and_rewrite_options_conflict(argv):
    with pytest.raises(SystemExit):
        bench_run.main(argv)
