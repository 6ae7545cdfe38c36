"""The tables of docs/validation.md against the data kept in examples/validation/results.

Every table that ``examples/validation/report.py`` prints stands in the docs between the
markers ``<!-- report: NAME -->`` and ``<!-- /report -->``; its rows must be the ones the
report prints from the kept data, in order and character for character, except the rows the
docs mark ``(no data kept)`` in their first cell (their runs are lost), which the comparison
leaves out. A table outside the markers has only such rows. So a number in the docs without
data behind it fails here. Also: what ``results/keep.sh`` keeps and ``seed.py`` gives back is
reused, not run again, by ``capswim sweep`` and ``capswim critical`` (a tiny real campaign).
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from capswim import io, studies

REPO = Path(__file__).resolve().parents[1]
VALIDATION = REPO / "examples" / "validation"
DOCS = REPO / "docs" / "validation.md"
KEEP = VALIDATION / "results" / "keep.sh"
SEED = VALIDATION / "seed.py"
BLOCK = re.compile(r"^<!-- report: (\S+) -->\n(.*?)^<!-- /report -->$", re.S | re.M)


def _report_module():
    spec = importlib.util.spec_from_file_location("validation_report", VALIDATION / "report.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module                # its dataclass looks its module up
    spec.loader.exec_module(module)
    return module


report = _report_module()


def blocks(text: str) -> dict[str, list[str]]:
    """The report blocks of a Markdown text: name -> the table's lines (header, separator,
    rows). A name twice is an error."""
    found: dict[str, list[str]] = {}
    for name, body in BLOCK.findall(text):
        assert name not in found, f"report block {name!r} twice"
        found[name] = [line for line in body.splitlines() if line.strip()]
    return found


def marked(row: str) -> bool:
    """Whether a table row is marked as having no data: in its first cell."""
    cells = row.strip().strip("|").split("|")
    return report.NO_DATA in cells[0]


def differences(docs: str, printed: str) -> list[str]:
    """What differs between the docs' report blocks and those report.py printed: a docs block
    the report lacks, another header, or rows (unmarked, in order) that are not the printed
    ones; and a printed block with rows that the docs lack."""
    ours, theirs = blocks(docs), blocks(printed)
    out = []
    for name, lines in ours.items():
        if name not in theirs:
            out.append(f"{name}: docs/validation.md has a report block that report.py does not print")
            continue
        if lines[:2] != theirs[name][:2]:
            out.append(f"{name}: header {lines[:1]} against report.py's {theirs[name][:1]}")
        rows = [r for r in lines[2:] if not marked(r)]
        if rows != theirs[name][2:]:
            extra = [r for r in rows if r not in theirs[name][2:]]
            lacking = [r for r in theirs[name][2:] if r not in rows]
            out.append(f"{name}: rows differ; in the docs only: {extra}; printed only: {lacking}"
                       if extra or lacking else f"{name}: the rows are in another order")
    for name, lines in theirs.items():
        if name not in ours and len(lines) > 2:
            out.append(f"{name}: report.py prints rows from kept data that docs/validation.md lacks")
    return out


def tables_outside_blocks(text: str) -> list[list[str]]:
    """The Markdown tables (runs of lines starting with "|") outside the report blocks."""
    text = BLOCK.sub("", text)
    tables, current = [], []
    for line in text.splitlines() + [""]:
        if line.lstrip().startswith("|"):
            current.append(line.strip())
        elif current:
            tables.append(current)
            current = []
    return tables


@pytest.fixture(scope="module")
def printed() -> str:
    return report.report(report.RESULTS, live=False)


def test_the_docs_tables_are_those_report_py_prints_from_the_kept_data(printed):
    docs = DOCS.read_text(encoding="utf-8")
    assert differences(docs, printed) == []
    # the tables with data are there, each with rows compared
    ours = blocks(docs)
    with_data = {n for n, lines in ours.items() if any(not marked(r) for r in lines[2:])}
    assert {"sphere_43", "sphere_stall", "sphere_53", "ca0_43_sphere", "tolerance",
            "shear"} <= with_data


def test_every_other_table_row_of_the_docs_is_marked_no_data_kept():
    tables = tables_outside_blocks(DOCS.read_text(encoding="utf-8"))
    assert len(tables) >= 2                                 # the tables without data are found
    for table in tables:
        assert re.fullmatch(r"\|(\s*:?-+:?\s*\|)+", table[1]), table[:2]     # a real table
        unmarked = [r for r in table[2:] if not marked(r)]
        assert unmarked == [], f"rows without data and without {report.NO_DATA!r}: {unmarked}"


def test_the_comparison_fails_when_one_number_of_the_docs_changes(printed):
    docs = DOCS.read_text(encoding="utf-8")
    row = "| puller, 0.15 | ruptures at t = 4.32 | 0.146 |"
    assert row in docs and differences(docs, printed) == []
    changed = docs.replace(row, row.replace("4.32", "4.33"))
    assert any(d.startswith("sphere_43: rows differ") and "4.33" in d
               for d in differences(changed, printed))
    # a row marked as having no data is left out; unmarked, the same row fails
    marked_row = next(r for lines in blocks(docs).values() for r in lines[2:] if marked(r))
    unmarked = docs.replace(marked_row, marked_row.replace(" " + report.NO_DATA, ""), 1)
    assert differences(unmarked, printed) != []
    # a table that the report prints with rows but the docs lack
    assert any("docs/validation.md lacks" in d for d in differences("", printed))


def test_no_kept_file_is_ignored_by_git():
    """The kept data must reach a fresh clone: .gitignore's ``runs/`` (live run folders) must
    not hide a kept critical search's ``runs/``."""
    if not (REPO / ".git").exists():
        pytest.skip("not a git checkout")
    files = [str(p.relative_to(REPO)) for p in (VALIDATION / "results").rglob("*") if p.is_file()]
    assert any("/runs/" in f for f in files)
    res = subprocess.run(["git", "check-ignore", "--no-index", "--stdin"], cwd=REPO, text=True,
                         input="\n".join(files), capture_output=True)
    assert res.returncode == 1 and res.stdout == "", f"ignored by git: {res.stdout[:300]}"


def test_report_py_bad_arguments_exit_2_with_one_line(tmp_path):
    for args in (["--site"], ["--site", str(tmp_path / "none")], ["a", "b"], ["--bogus"],
                 [str(KEEP)]):
        res = subprocess.run([sys.executable, str(VALIDATION / "report.py"), *args],
                             capture_output=True, text=True)
        assert res.returncode == 2 and res.stdout == "", args
        assert res.stderr.startswith("report.py: ") and res.stderr.count("\n") == 1, res.stderr
    # a run without snapshots: no site to keep
    res = subprocess.run([sys.executable, str(VALIDATION / "report.py"), "--site", str(tmp_path)],
                         capture_output=True, text=True)
    assert (res.returncode, res.stdout) == (0, "")


# ---------------------------------------------------------------------------
# keep.sh and seed.py: a kept campaign is not run again
# ---------------------------------------------------------------------------

def refuse_to_run(config, out_dir, *, resume, progress):
    """A runner for the reuse checks: any run it is asked for is a kept run run again."""
    raise AssertionError(f"{out_dir} was run again")


def _keep(name: str, folder: Path, results: Path, **env) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(KEEP), name, str(folder)], capture_output=True, text=True,
                          env={**os.environ, "RESULTS": str(results), "PYTHON": sys.executable,
                               **env})


def _seed(results: Path, out: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SEED), str(results), str(out), *args],
                          capture_output=True, text=True)


@pytest.mark.e2e
def test_a_kept_sweep_is_reused_not_run_again(tmp_path, dask_client, cheap_shear_case,
                                              monkeypatch):
    (tmp_path / "case.toml").write_text(cheap_shear_case)
    sweep = tmp_path / "tiny.toml"
    sweep.write_text('base = "case.toml"\n[vary]\n"capsule.Ca" = [0.05, 0.3]\n')
    plan = studies.load_sweep(sweep)
    live = studies.run_sweep(plan, tmp_path / "live" / "tiny", client=dask_client, progress=False)
    assert live.n_completed == 2
    kept = tmp_path / "results"
    assert _keep("tiny", tmp_path / "live" / "tiny", kept).returncode == 0
    for case in plan.cases:                  # the three files and the site, nothing else
        files = {p.name for p in (kept / "tiny" / case.name).iterdir()}
        assert files == {"summary.json", "config.toml", "timeseries.csv.gz", "damage_site.json"}
        site = json.loads((kept / "tiny" / case.name / "damage_site.json").read_text())
        assert site["from"] == "z axis" and 0.0 <= site["angle_deg"] <= 90.0
    seeded = _seed(kept, tmp_path / "out", "tiny", str(sweep))
    assert seeded.returncode == 0 and "Ca=0.05, Ca=0.3" in seeded.stdout, seeded.stderr
    again = studies.run_sweep(plan, tmp_path / "out" / "tiny", client=dask_client,
                              runner=refuse_to_run, progress=False)
    assert (again.reused, again.n_completed, again.n_failed) == (2, 2, 0)
    assert again.records == live.records
    # seeding again copies nothing: what the folder holds is kept
    assert _seed(kept, tmp_path / "out", "tiny", str(sweep)).stdout == ""
    # keeping the seeded folder (no snapshots) keeps the sites it was given
    sites = {c.name: (kept / "tiny" / c.name / "damage_site.json").read_text() for c in plan.cases}
    assert _keep("tiny", tmp_path / "out" / "tiny", kept).returncode == 0
    assert {c.name: (kept / "tiny" / c.name / "damage_site.json").read_text()
            for c in plan.cases} == sites
    # the report prints the kept cases as it prints the live ones, the site included
    monkeypatch.setattr(report, "sweep_cases", lambda name: plan.cases)
    table = report.sweep_table("tiny", "tiny")
    rows = table(kept).rows
    assert rows == table(tmp_path / "live").rows and len(rows) == 2
    assert all(r[-1].endswith("deg from the z axis") for r in rows)


@pytest.mark.e2e
def test_a_kept_critical_search_is_reused_not_run_again(tmp_path, dask_client, cheap_shear_case):
    base = tomllib.loads(cheap_shear_case)
    search = dict(base=base, preset=None, low=0.05, high=0.3, tol=0.1)
    live = studies.find_critical(**search, out_dir=tmp_path / "live" / "crit", client=dask_client,
                                 progress=False)
    kept = tmp_path / "results"
    assert _keep("crit", tmp_path / "live" / "crit", kept).returncode == 0
    assert (kept / "crit" / io.CRITICAL_FILE).is_file()
    names = sorted(p.name for p in (kept / "crit" / io.RUNS_DIR).iterdir())
    assert len(names) == len(live.evaluations) >= 3
    assert _seed(kept, tmp_path / "out", "crit").returncode == 0
    # the same request: the record is the answer; nothing runs
    again = studies.find_critical(**search, out_dir=tmp_path / "out" / "crit", client=dask_client,
                                  runner=refuse_to_run, progress=False)
    assert (again.low, again.high) == (live.low, live.high)
    # a finer one reuses every kept run and runs only new values (they write a run.log)
    finer = studies.find_critical(**{**search, "tol": 0.05}, out_dir=tmp_path / "out" / "crit",
                                  client=dask_client, progress=False)
    assert finer.high - finer.low <= 0.05
    runs = tmp_path / "out" / "crit" / io.RUNS_DIR
    assert not any((runs / n / io.LOG_FILE).exists() for n in names)
    assert any((p / io.LOG_FILE).exists() for p in runs.iterdir() if p.name not in names)


def test_keep_thins_a_long_time_series_and_refuses_bad_input(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "summary.json").write_text(json.dumps({"status": "completed", "d_max": 0.0}))
    (run / "config.toml").write_text("")
    (run / "timeseries.csv").write_text("t,d_max\n" + "".join(f"{k / 10},0\n" for k in range(11)))
    assert _keep("thin", run, tmp_path / "kept", EVERY="4").returncode == 0
    import gzip
    rows = gzip.decompress((tmp_path / "kept" / "thin" / "run" / "timeseries.csv.gz")
                           .read_bytes()).decode().splitlines()
    assert rows == ["t,d_max", "0.0,0", "0.4,0", "0.8,0", "1.0,0"]       # every 4th, and the last
    assert not (tmp_path / "kept" / "thin" / "run" / "damage_site.json").exists()
    # a run's own damage_site.json that is not a record is not kept, and keep.sh says so
    (run / "damage_site.json").write_bytes(b"\x00{not json")
    res = _keep("thin", run, tmp_path / "kept")
    assert res.returncode == 0 and "not a damage site record" in res.stderr
    assert not (tmp_path / "kept" / "thin" / "run" / "damage_site.json").exists()
    (run / "damage_site.json").unlink()
    for bad, env in ((["thin", str(run)], {"EVERY": "0"}), (["../x", str(run)], {}),
                     (["thin", str(tmp_path / "none")], {}), (["thin"], {})):
        res = subprocess.run(["bash", str(KEEP), *bad], capture_output=True, text=True,
                             env={**os.environ, "RESULTS": str(tmp_path / "kept"), **env})
        assert res.returncode == 2 and res.stderr.count("\n") == 1, (bad, res.stderr)
    # seed.py: a bad call is exit 2 and one line; a campaign with nothing kept, nothing done
    assert _seed(tmp_path, tmp_path / "out").returncode == 2
    nothing = _seed(tmp_path / "kept", tmp_path / "out", "other")
    assert (nothing.returncode, nothing.stdout, (tmp_path / "out").exists()) == (0, "", False)
