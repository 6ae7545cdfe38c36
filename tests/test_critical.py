"""The critical capillary number: k-section on a stand-in, then on Dask.

``critical_search`` takes ``evaluate(values) -> states``, so its logic is
tested against known thresholds without any run; ``find_critical`` is tested
with a stand-in runner on two local worker processes, and at the bottom the
``capswim critical`` command on a real, cheap case.
"""

from __future__ import annotations

import json
import math
import sys
import time
import types
from pathlib import Path

import cloudpickle
import numpy as np
import pytest

from capswim import io, studies
from capswim.config import config_from_dict, config_to_toml

cloudpickle.register_pickle_by_value(sys.modules[__name__])


def threshold_states(threshold, log=None):
    """evaluate() of a membrane that ruptures for Ca >= threshold."""
    def evaluate(values):
        if log is not None:
            log.append(list(values))
        return ["ruptured" if v >= threshold else ("damaged" if v > 0.06 else "undamaged")
                for v in values]
    return evaluate


@pytest.mark.parametrize("k", [1, 2, 3, 5])
@pytest.mark.parametrize("threshold", [0.0513, 0.0937, 0.1, 0.1499])
def test_bracket_contains_the_threshold_in_the_fewest_rounds(k, threshold):
    log = []
    res = studies.critical_search(threshold_states(threshold, log), 0.05, 0.15, tol=0.01, parallel=k)
    assert res.low < threshold <= res.high
    assert 0 < res.width <= 0.01
    # every round divides the bracket by k + 1: ceil(log(10) / log(k + 1)) rounds
    assert res.rounds == math.ceil(math.log(10) / math.log(k + 1) - 1e-12)
    assert res.width == pytest.approx(0.1 / (k + 1) ** res.rounds, rel=1e-9)
    assert log[0] == [0.05, 0.15] and all(len(v) == k for v in log[1:])
    assert len(res.evaluations) == 2 + k * res.rounds
    assert res.estimate == pytest.approx(0.5 * (res.low + res.high))
    assert abs(res.estimate - threshold) <= 0.5 * res.width
    assert res.non_monotone == ()


def test_candidates_are_equally_spaced_interior_points():
    log = []
    studies.critical_search(threshold_states(0.0937, log), 0.05, 0.15, tol=0.02, parallel=3)
    assert log[1] == [0.075, 0.1, 0.125]
    assert log[2] == [0.08125, 0.0875, 0.09375]


def test_end_points_must_bracket_the_threshold():
    with pytest.raises(studies.BracketError, match="low end 0.05 already ruptures"):
        studies.critical_search(threshold_states(0.04), 0.05, 0.15)
    with pytest.raises(studies.BracketError, match="high end 0.15 does not rupture"):
        studies.critical_search(threshold_states(0.2), 0.05, 0.15)


def test_a_non_monotone_round_is_reported_and_the_lowest_rupture_kept():
    # ruptures in [0.07, 0.08) and above 0.12 only
    def evaluate(values):
        return ["ruptured" if (0.07 <= v < 0.08 or v >= 0.12) else "damaged" for v in values]

    res = studies.critical_search(evaluate, 0.05, 0.15, tol=0.01, parallel=4)
    # round 1: 0.07 0.09 0.11 0.13 -> R D D R; keeps [0.05, 0.07]
    assert (res.low, res.high) == (pytest.approx(0.066), pytest.approx(0.07))
    assert len(res.non_monotone) == 1
    assert "0.09, 0.11 did not rupture above the rupture at 0.07" in res.non_monotone[0]


def test_damage_criterion_brackets_the_onset_of_damage():
    def evaluate(values):              # damaged from 0.0712, ruptured from 0.1234
        return ["ruptured" if v >= 0.1234 else ("damaged" if v >= 0.0712 else "undamaged")
                for v in values]

    onset = studies.critical_search(evaluate, 0.05, 0.15, tol=0.005, parallel=3,
                                    criterion="damaged")
    assert onset.low < 0.0712 <= onset.high and onset.width <= 0.005
    assert onset.criterion == "damaged"
    rupture = studies.critical_search(evaluate, 0.05, 0.15, tol=0.005, parallel=3)
    assert rupture.low < 0.1234 <= rupture.high and rupture.criterion == "ruptured"
    # a damaged low end is not below the onset; an undamaged high end is not above it
    with pytest.raises(studies.BracketError, match="low end 0.08 is already damaged: lower --low"):
        studies.critical_search(evaluate, 0.08, 0.15, criterion="damaged")
    with pytest.raises(studies.BracketError, match="high end 0.07 is not damaged: raise --high"):
        studies.critical_search(evaluate, 0.05, 0.07, criterion="damaged")


@pytest.mark.parametrize("kwargs, match", [
    (dict(criterion="broken"), "criterion: 'broken' is not allowed: expected one of 'ruptured', 'damaged'"),
    (dict(low=0.2, high=0.1), "low < high"),
    (dict(tol=0.0), "tol"),
    (dict(tol=-1.0), "tol"),
    (dict(tol=1e-14), "resolution"),
    (dict(parallel=0), "parallel"),
    (dict(low=0.1, high=0.1 + 1e-14, tol=1e-10), "equal to 12 significant digits"),
])
def test_bad_search_arguments(kwargs, match):
    args = dict(low=0.05, high=0.15, tol=0.01, parallel=2) | kwargs
    with pytest.raises(ValueError, match=match):
        studies.critical_search(threshold_states(0.1), **args)
    with pytest.raises(ValueError, match=match):
        studies.eager_search(lambda v, r: None, lambda: [], **args)


def test_evaluate_must_answer_every_value():
    with pytest.raises(RuntimeError, match="1 states for 2 values"):
        studies.critical_search(lambda v: ["damaged"], 0.05, 0.15)


# ---------------------------------------------------------------------------
# the eager schedule, on a simulated cluster
# ---------------------------------------------------------------------------

class SimulatedCluster:
    """``workers`` workers that run the started values first come, first served; a value
    below ``threshold`` takes ``slow`` time units (a run to t_end), one above ``fast`` (a
    rupture). ``clock`` is the makespan so far."""

    def __init__(self, threshold, workers, slow=10.0, fast=1.0, states=None, stop_delay=0.01,
                 durations=None):
        self.threshold, self.workers, self.slow, self.fast = threshold, workers, slow, fast
        self.states = states or (lambda v: "ruptured" if v >= threshold else "damaged")
        self.durations = durations or {}
        self.clock, self.queue, self.running, self.started = 0.0, [], {}, []
        self.stop_delay, self.halted, self.stops = stop_delay, set(), []

    def _fill(self):
        while self.queue and len(self.running) < self.workers:
            v = self.queue.pop(0)
            up = self.states(v) == "ruptured"
            self.running[v] = self.clock + self.durations.get(v, self.fast if up else self.slow)

    def start(self, value, rnd):
        assert value not in self.running and value not in self.queue, f"{value} started twice"
        self.started.append(value)
        self.queue.append(value)
        self._fill()

    def stop(self, value):
        """A run asked to stop ends ``stop_delay`` later without a state (a queued one
        as soon as it would start), unless it ends sooner by itself."""
        self.stops.append(value)
        if value in self.queue:
            self.queue.remove(value)
            self.running[value] = self.clock
            self.halted.add(value)
        elif self.running[value] > self.clock + self.stop_delay:
            self.running[value] = self.clock + self.stop_delay
            self.halted.add(value)

    def finished(self):
        t = min(self.running.values())
        self.clock = t
        done = sorted(v for v, end in self.running.items() if end == t)
        for v in done:
            del self.running[v]
        self._fill()
        out = [(v, None if v in self.halted else self.states(v)) for v in done]
        self.halted -= set(done)
        return out

    def evaluate(self, values):
        """The rounds schedule on the same cluster: a round ends with its slowest run."""
        for v in values:
            self.start(v, None)
        states = {}
        while len(states) < len(values):
            states.update(self.finished())
        return [states[v] for v in values]


def eager(cluster, low=0.05, high=0.15, **kwargs):
    return studies.eager_search(cluster.start, cluster.finished, low, high,
                                parallel=cluster.workers, **kwargs)


def test_eager_candidates_split_the_widest_gap_the_runs_in_progress_leave():
    from capswim.studies.search import eager_candidates

    # of equal gaps the upper one first: there a value not needed in the end is a rupture,
    # which stops early
    assert eager_candidates(0.05, 0.15, [], 0.01, 3) == [0.1, 0.125, 0.075]
    # a run in progress at 0.1 cuts the bracket: the next values halve the two halves
    assert eager_candidates(0.05, 0.15, [0.1, 0.3], 0.01, 2) == [0.125, 0.075]
    assert eager_candidates(0.05, 0.15, [0.1, 0.075, 0.125], 0.02, 9) == [
        0.1375, 0.1125, 0.0875, 0.0625]            # gaps of 0.025, then 0.0125 <= 0.02
    assert eager_candidates(0.05, 0.15, [], 0.1, 3) == []          # already narrow enough
    assert eager_candidates(0.05, 0.15, [], 0.01, 0) == []
    # a run already begun in the gap's middle half is taken instead of the midpoint
    assert eager_candidates(0.05, 0.15, [], 0.01, 2, preferred=[0.06, 0.09]) == [0.09, 0.12]
    assert eager_candidates(0.05, 0.15, [], 0.01, 1, preferred=[0.06, 0.13]) == [0.1]


@pytest.mark.parametrize("workers", [1, 2, 3, 5])
@pytest.mark.parametrize("threshold", [0.0513, 0.0937, 0.1, 0.1499])
def test_eager_search_brackets_the_threshold(workers, threshold):
    cluster = SimulatedCluster(threshold, workers)
    res = eager(cluster, tol=0.01)
    assert res.low < threshold <= res.high and 0 < res.width <= 0.01
    assert res.non_monotone == () and not cluster.running and not cluster.queue
    assert res.schedule == "eager"
    assert cluster.started[:2] == [0.05, 0.15]
    assert sorted(v for v, _, _ in res.evaluations) == sorted(cluster.started)
    assert len(set(cluster.started)) == len(cluster.started)              # no value twice
    if workers == 1:            # one worker: the values of bisection, the rounds schedule's
        log = []
        rounds = studies.critical_search(threshold_states(threshold, log), 0.05, 0.15,
                                         tol=0.01, parallel=1)
        assert cluster.started == [v for batch in log for v in batch]
        assert (res.low, res.high) == (rounds.low, rounds.high)


@pytest.mark.parametrize("workers, band", [(2, (0.6, 0.75)), (4, (0.55, 0.7)),
                                           (8, (0.35, 0.5))])
def test_eager_search_finishes_sooner_than_rounds_when_run_times_differ(workers, band):
    # runs that do not rupture take 10 times as long as ruptures (they go on to t_end); over
    # 25 thresholds, eager never takes longer than rounds, 0.70, 0.63 and 0.43 of its time on
    # average with 2, 4 and 8 workers (measured), and needs fewer runs
    ratios, runs = [], []
    for threshold in np.linspace(0.052, 0.148, 25):
        fast, slow = SimulatedCluster(threshold, workers), SimulatedCluster(threshold, workers)
        res = eager(fast, tol=0.01)
        ref = studies.critical_search(slow.evaluate, 0.05, 0.15, tol=0.01, parallel=workers)
        assert res.low < threshold <= res.high and res.width <= 0.01 and ref.width <= 0.01
        ratios.append(fast.clock / slow.clock)
        runs.append((len(fast.started), len(slow.started)))
    assert max(ratios) <= 1.0 + 1e-12
    assert band[0] < np.mean(ratios) < band[1], np.mean(ratios)
    assert sum(a for a, _ in runs) < sum(b for _, b in runs)


def test_eager_search_from_a_stall_bracket_waits_for_one_stall_on_three_workers():
    # docs/validation.md 9: from 0.05-0.08 at (4, 3) the runs that do not rupture stall for
    # about 7 hours, ruptures take minutes (100 : 1 here); with three workers the eager search
    # ends after one stall whatever the threshold, k-section rounds after two for some
    eager_ends, round_ends = [], []
    for threshold in np.linspace(0.051, 0.079, 29):
        fast = SimulatedCluster(threshold, 3, slow=100.0)
        res = eager(fast, 0.05, 0.08, tol=0.01)
        slow = SimulatedCluster(threshold, 3, slow=100.0)
        studies.critical_search(slow.evaluate, 0.05, 0.08, tol=0.01, parallel=3)
        assert res.low < threshold <= res.high and res.width <= 0.0075 + 1e-12
        eager_ends.append(fast.clock / 100.0)
        round_ends.append(slow.clock / 100.0)
    assert 1.0 <= min(eager_ends) and max(eager_ends) <= 1.05
    assert 1.9 <= max(round_ends) <= 2.1


@pytest.mark.parametrize("workers, band", [(2, (0.88, 0.96)), (3, (0.86, 0.94)),
                                           (8, (0.93, 0.99))])
def test_eager_search_stops_the_runs_the_bracket_has_left(workers, band):
    # over 25 thresholds (runs that do not rupture 10 times as long as ruptures), stopping
    # the runs whose value the bracket has left never lengthens a search, shortens it by
    # 7.5, 10 and 3.4 % on average with 2, 3 and 8 workers (measured; by up to 38 % for one
    # threshold with 2), and never stops an end or a value inside the final bracket
    ratios = []
    for threshold in np.linspace(0.052, 0.148, 25):
        waits, stops = SimulatedCluster(threshold, workers), SimulatedCluster(threshold, workers)
        ref = eager(waits, tol=0.01)
        res = eager(stops, tol=0.01, stop=stops.stop)
        assert res.low < threshold <= res.high and 0 < res.width <= 0.01
        assert not stops.running and not stops.queue
        assert set(res.stopped) == set(stops.stops) - {v for v, _, _ in res.evaluations}
        assert sorted([v for v, _, _ in res.evaluations] + list(res.stopped)) == \
            sorted(stops.started)                          # every run: a state, or stopped
        assert not {0.05, 0.15} & set(stops.stops)
        assert all(not res.low < v < res.high for v in res.stopped)
        assert len(ref.stopped) == 0 and res.non_monotone == ()
        ratios.append(stops.clock / waits.clock)
    assert max(ratios) <= 1.0 + 1e-12 and min(ratios) < 0.85
    assert band[0] < np.mean(ratios) < band[1], np.mean(ratios)


def test_a_stopped_value_whose_gap_opens_again_is_run_again():
    # ruptures in [0.08, 0.11) and from 0.14 on; 0.125 ends first (no rupture), so 0.1 and
    # 0.075 are asked to stop, but 0.1 ends by itself first, as a rupture: the bracket opens
    # below 0.1 again. 0.075 is not started again while it is stopping, and is once it
    # has stopped (a real one resumes its checkpoint); it then has a state, not "stopped"
    holes = SimulatedCluster(0.14, 4, states=lambda v: "ruptured" if (
        0.08 <= v < 0.11 or v >= 0.14) else "damaged", stop_delay=1.0,
        durations={0.15: 1.0, 0.125: 2.0, 0.1: 2.5})
    res = eager(holes, tol=0.01, stop=holes.stop)
    assert holes.stops[:2] == [0.1, 0.075] and holes.started.count(0.075) == 2
    assert (res.low, res.high) == (0.075, 0.08125) and 0.075 not in res.stopped
    assert any("0.125 did not rupture" in n for n in res.non_monotone)
    assert not holes.running and not holes.queue
    with pytest.raises(RuntimeError, match="not asked to stop"):
        studies.eager_search(lambda v, r: None, lambda: [(0.05, None)], 0.05, 0.15,
                             stop=lambda v: None)


def test_eager_search_end_points_and_contradictions():
    with pytest.raises(studies.BracketError, match="low end 0.05 already ruptures"):
        eager(SimulatedCluster(0.04, 2))
    with pytest.raises(studies.BracketError, match="high end 0.15 does not rupture"):
        eager(SimulatedCluster(0.2, 3))
    # ruptures in [0.07, 0.08) and above 0.12 only: the lowest rupture is kept, and the
    # values that did not rupture above it are noted
    holes = SimulatedCluster(0.12, 4, states=lambda v: "ruptured" if (
        0.07 <= v < 0.08 or v >= 0.12) else "damaged")
    res = eager(holes, tol=0.01)
    assert res.low < res.high <= 0.08 and 0.07 <= res.high and res.width <= 0.01
    assert res.non_monotone and all("did not rupture above the rupture at" in n
                                    for n in res.non_monotone)
    with pytest.raises(RuntimeError, match="not in progress"):
        studies.eager_search(lambda v, r: None, lambda: [(0.3, "damaged")], 0.05, 0.15)
    for kwargs, match in [(dict(parallel=0), "parallel"), (dict(tol=0.0), "tol"),
                          (dict(criterion="torn"), "criterion")]:
        with pytest.raises(ValueError, match=match):
            studies.eager_search(lambda v, r: None, lambda: [], 0.05, 0.15, **kwargs)


# ---------------------------------------------------------------------------
# find_critical on Dask, with a stand-in runner
# ---------------------------------------------------------------------------

def fake_run(config, out_dir, *, resume, progress):
    """Ruptures for Ca >= 0.1234 (+ beta / 100); logs its calls."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "calls.log", "a") as fh:
        fh.write(f"resume={resume}\n")
    (out / "config.toml").write_text(config_to_toml(config))
    time.sleep(0.1)
    ca = config.capsule.Ca
    if ca == 0.077:
        raise FloatingPointError("diverged")
    rup = ca >= 0.1234 + config.squirmer.beta / 100
    summary = {"state": "ruptured" if rup else "damaged", "d_max": 0.9 if rup else 0.5,
               "t_rupture": 1.0 if rup else None, "t_end": 2.0, "steps": 3, "min_gap": 0.2,
               "wall_seconds": 0.1, "status": "completed", "failure_reason": None,
               "volume_drift": 0.08 if ca == 0.15 else -0.01}
    (out / "summary.json").write_text(json.dumps(summary))
    return types.SimpleNamespace(summary=summary)


@pytest.fixture
def client(dask_client):
    return dask_client


def n_calls(out: Path) -> int:
    return sum(len(p.read_text().splitlines()) for p in out.glob("runs/*/calls.log"))


def test_find_critical_writes_runs_and_json_and_reuses_them(tmp_path, client, capsys):
    base = {"squirmer": {"beta": 0.0}, "run": {"t_end": 2.0}}
    rounds = dict(schedule="rounds")
    res = studies.find_critical(base=base, preset=None, low=0.05, high=0.15, tol=0.005,
                                out_dir=tmp_path, client=client, runner=fake_run,
                                progress=False, **rounds)
    assert res.low < 0.1234 <= res.high and res.width <= 0.005
    doc = json.loads((tmp_path / "critical.json").read_text())
    assert doc["status"] == "completed" and doc["parameter"] == "capsule.Ca"
    assert doc["criterion"] == "ruptured" and doc["schedule"] == "rounds"
    assert doc["bracket"] == [res.low, res.high] and doc["estimate"] == res.estimate
    assert doc["config"]["squirmer"]["beta"] == 0.0
    # two workers: two candidates per round
    assert len(doc["runs"]) == 2 + 2 * res.rounds == len(res.evaluations)
    names = sorted(p.name for p in (tmp_path / "runs").iterdir())
    assert names == sorted(r["name"] for r in doc["runs"])
    assert "Ca=0.05" in names and "Ca=0.15" in names
    for r in doc["runs"]:
        assert r["state"] == ("ruptured" if r["capsule.Ca"] >= 0.1234 else "damaged")
    calls = n_calls(tmp_path)
    assert calls == len(doc["runs"])
    # each run's volume drift is recorded, and the command flags the one past 5 %
    assert {r["name"]: r["volume_drift"] for r in doc["runs"]}["Ca=0.15"] == 0.08
    assert {r["volume_drift"] for r in doc["runs"]} == {0.08, -0.01}
    from capswim.cli import _critical_records, _print_drift_warnings
    _print_drift_warnings(_critical_records(tmp_path))
    err = capsys.readouterr().err.splitlines()
    assert err == ["capswim: warning: Ca=0.15: the enclosed volume has changed by +8.0 % at "
                   "t = 2; the flow conserves it, so this is quadrature error (docs/model.md "
                   "section 7.5) and it biases the deformation and the damage; "
                   "numerics.volume_correction = true removes it"]
    # re-running reuses every finished run
    again = studies.find_critical(base=base, preset=None, low=0.05, high=0.15, tol=0.005,
                                  out_dir=tmp_path, client=client, runner=fake_run,
                                  progress=False, **rounds)
    assert (again.low, again.high) == (res.low, res.high)
    assert n_calls(tmp_path) == calls
    # a finished search of the same request is not searched again, whatever the candidates
    # per round (one candidate a round would try midpoints: new values, new runs)
    record = (tmp_path / "critical.json").read_text()
    one = studies.find_critical(base=base, preset=None, low=0.05, high=0.15, tol=0.005,
                                out_dir=tmp_path, client=client, runner=fake_run, progress=False,
                                parallel=1, **rounds)
    assert (one.low, one.high, one.rounds) == (res.low, res.high, res.rounds)
    assert res.schedule == one.schedule == "rounds"       # read back from critical.json
    assert one.evaluations == res.evaluations
    assert n_calls(tmp_path) == calls and (tmp_path / "critical.json").read_text() == record
    # a finer tolerance goes on from the same runs
    finer = studies.find_critical(base=base, preset=None, low=0.05, high=0.15, tol=0.001,
                                  out_dir=tmp_path, client=client, runner=fake_run,
                                  progress=False, **rounds)
    assert finer.low < 0.1234 <= finer.high and finer.width <= 0.001
    assert n_calls(tmp_path) == len(finer.evaluations) == calls + 2 * (finer.rounds - res.rounds)


def test_find_critical_eager_resumes_begun_runs_and_reuses_finished_ones(tmp_path, client):
    from capswim.config import config_from_dict

    base = {"squirmer": {"beta": 0.0}, "run": {"t_end": 2.0}}
    # a run begun earlier (its config, no summary: stopped part-way) inside the bracket,
    # and one of another configuration, which the search must leave alone
    begun = tmp_path / "runs" / "Ca=0.09"
    begun.mkdir(parents=True)
    (begun / "config.toml").write_text(config_to_toml(config_from_dict(
        base | {"capsule": {"Ca": 0.09}})))
    other = tmp_path / "runs" / "Ca=0.11"
    other.mkdir()
    (other / "config.toml").write_text(config_to_toml(config_from_dict(
        {"squirmer": {"beta": 1.0}, "capsule": {"Ca": 0.11}})))
    # and one that failed numerically, nearer the midpoint 0.1: not preferred (the search
    # would stop on it)
    broken = tmp_path / "runs" / "Ca=0.0999"
    broken.mkdir()
    (broken / "config.toml").write_text(config_to_toml(config_from_dict(
        base | {"capsule": {"Ca": 0.0999}})))
    (broken / "summary.json").write_text(json.dumps({"status": "failed", "state": None,
                                                     "failure_reason": "diverged"}))
    res = studies.find_critical(base=base, preset=None, low=0.05, high=0.15, tol=0.005,
                                out_dir=tmp_path, client=client, runner=fake_run,
                                progress=False)
    assert res.low < 0.1234 <= res.high and res.width <= 0.005
    doc = json.loads((tmp_path / "critical.json").read_text())
    assert doc["status"] == "completed" and doc["schedule"] == "eager"
    values = [r["capsule.Ca"] for r in doc["runs"]]
    assert len(values) == len(set(values)) == len(res.evaluations)
    assert 0.09 in values and 0.11 not in values and 0.0999 not in values
    assert (begun / "calls.log").read_text() == "resume=True\n"          # its checkpoint resumed
    assert not (other / "calls.log").exists()
    rounds = {r["capsule.Ca"]: r["round"] for r in doc["runs"]}           # (in order finished)
    assert rounds[0.05] == rounds[0.15] == 0 < rounds[0.09]
    for r in doc["runs"]:
        assert r["state"] == ("ruptured" if r["capsule.Ca"] >= 0.1234 else "damaged")
    calls = n_calls(tmp_path)
    assert calls == len(values)
    # re-running reuses every finished run, with either schedule
    for schedule in ("eager", "rounds"):
        again = studies.find_critical(base=base, preset=None, low=0.05, high=0.15, tol=0.005,
                                      out_dir=tmp_path, client=client, runner=fake_run,
                                      progress=False, schedule=schedule)
        assert (again.low, again.high) == (res.low, res.high) and n_calls(tmp_path) == calls
    # a finer tolerance goes on from the same runs, one value at a time on one worker
    finer = studies.find_critical(base=base, preset=None, low=0.05, high=0.15, tol=0.001,
                                  out_dir=tmp_path, client=client, runner=fake_run,
                                  progress=False, parallel=1)
    assert finer.low < 0.1234 <= finer.high and finer.width <= 0.001
    fresh = {v for v, _, _ in finer.evaluations} - set(values)
    assert fresh and n_calls(tmp_path) == calls + len(fresh)              # nothing run twice
    with pytest.raises(ValueError, match="schedule: 'lazy' is not allowed: expected one of "
                                         "'eager', 'rounds'"):
        studies.find_critical(base=base, preset=None, low=0.05, high=0.15, out_dir=tmp_path / "x",
                              client=client, runner=fake_run, progress=False, schedule="lazy")
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("content", ["[1, 2]", '{"runs": null}', '{"runs": "x"}', "not json", "",
                                     '{"runs": [5, {"name": ["l"]}, {"name": "a", "volume_drift": true},'
                                     ' {"name": "b", "volume_drift": "x"}, {"name": "c"}]}'])
def test_drift_warnings_of_a_damaged_critical_json_are_none(tmp_path, capsys, content):
    """What is not a run record with a numeric drift is skipped, never a traceback."""
    from capswim.cli import _critical_records, _print_drift_warnings

    (tmp_path / "critical.json").write_text(content)
    _print_drift_warnings(_critical_records(tmp_path))
    assert capsys.readouterr().err == ""


def test_drift_warnings_of_an_older_search_come_from_its_run_summaries(tmp_path, capsys):
    """A record written before records held the drift takes it from its run's summary.json;
    a name that is not a run folder's is never followed."""
    from capswim.cli import _critical_records, _print_drift_warnings

    for name, drift in (("Ca=0.1", 0.35), ("Ca=0.2", 0.01), ("x", 0.4)):
        (tmp_path / "runs" / name).mkdir(parents=True)
        (tmp_path / "runs" / name / "summary.json").write_text(
            json.dumps({"volume_drift": drift, "t_end": 70.0}))
    runs = [{"name": "Ca=0.1", "t_end": 71.5}, {"name": "Ca=0.2"}, {"name": "../runs/x"},
            {"name": "Ca=0.3"}]
    (tmp_path / "critical.json").write_text(json.dumps({"runs": runs}))
    _print_drift_warnings(_critical_records(tmp_path))
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(
        "capswim: warning: Ca=0.1: the enclosed volume has changed by +35.0 % at t = 71.5;"), err


#: Seconds per unit of Ca above 0.05 that a run without rupture of stoppable_run takes.
STOPPABLE_PACE = 100.0


def stoppable_run(config, out_dir, *, resume, progress):
    """Ruptures for Ca >= 0.09 in 0.75 s; below, runs 1 + STOPPABLE_PACE (Ca - 0.05) seconds
    unless it finds the STOP file (looked for every 0.02 s, as a run does once a second):
    then it answers as a run does, with status "stopped" and the file removed."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "calls.log", "a") as fh:
        fh.write(f"resume={resume}\n")
    (out / "config.toml").write_text(config_to_toml(config))
    ca = config.capsule.Ca
    rup = ca >= 0.09
    summary = {"state": "ruptured" if rup else "damaged", "d_max": 0.9 if rup else 0.5,
               "t_rupture": 1.0 if rup else None, "t_end": 2.0, "steps": 3, "min_gap": 0.2,
               "wall_seconds": 0.1, "status": "completed", "failure_reason": None,
               "volume_drift": 0.0}
    end = time.monotonic() + (0.75 if rup else 1.0 + STOPPABLE_PACE * (ca - 0.05))
    while time.monotonic() < end:
        if (out / io.STOP_FILE).exists():
            (out / io.STOP_FILE).unlink()
            summary.update(status="stopped", failure_reason="stopped on request", t_end=1.0)
            break
        time.sleep(0.02)
    (out / "summary.json").write_text(json.dumps(summary))
    return types.SimpleNamespace(summary=summary)


def test_a_run_pool_stops_a_run_and_a_queued_one_when_it_begins(tmp_path, client):
    from capswim.studies.pool import RunPool

    cfg = {v: config_from_dict({"capsule": {"Ca": v}}) for v in (0.08, 0.085, 0.0875)}
    with RunPool(client, progress=False, desc="t", runner=stoppable_run) as pool:
        for v, c in cfg.items():                        # 4-4.75 s each, on 2 workers
            pool.submit(f"Ca={v}", c, tmp_path / f"Ca={v}")
        while not all((tmp_path / f"Ca={v}" / "config.toml").exists() for v in (0.08, 0.085)):
            time.sleep(0.05)
        pool.stop("Ca=0.08")                            # running
        pool.stop("Ca=0.0875")                          # queued: no directory yet
        assert not (tmp_path / "Ca=0.0875").exists()
        recs = {}
        while pool.pending:
            recs.update(pool.next_done())
    assert recs["Ca=0.08"]["status"] == recs["Ca=0.0875"]["status"] == "stopped"
    assert recs["Ca=0.085"]["status"] == "completed" and pool.failed == 0
    assert not list(tmp_path.glob(f"*/{io.STOP_FILE}"))
    # submitted again, a stopped run resumes (a real one from its checkpoint) and ends; a
    # STOP file left from before is not taken as this pool's request
    (tmp_path / "Ca=0.08" / io.STOP_FILE).touch()
    with RunPool(client, progress=False, desc="t", runner=stoppable_run) as pool:
        pool.submit("Ca=0.08", cfg[0.08], tmp_path / "Ca=0.08")
        (name, rec), = pool.next_done()
    assert rec["status"] == "completed"
    assert (tmp_path / "Ca=0.08" / "calls.log").read_text().splitlines()[-1] == "resume=True"
    # a request that comes after the run has ended is not left behind for the next run
    fast = config_from_dict({"capsule": {"Ca": 0.1}})
    with RunPool(client, progress=False, desc="t", runner=stoppable_run) as pool:
        pool.submit("Ca=0.1", fast, tmp_path / "Ca=0.1")
        while not (tmp_path / "Ca=0.1" / "summary.json").exists():
            time.sleep(0.02)
        (tmp_path / "Ca=0.1" / io.STOP_FILE).touch()
        (_, rec), = pool.next_done()
    assert rec["status"] == "completed" and not (tmp_path / "Ca=0.1" / io.STOP_FILE).exists()


def test_ctrl_c_in_a_study_stops_its_begun_runs_at_their_own_checkpoint(tmp_path, client):
    # Ctrl-C as the first run ends: the run going on the other worker (4 s long) gets its
    # STOP file and stops within the grace period, as a run does, instead of being
    # cancelled from its last checkpoint; the queued one is cancelled as before
    from capswim.studies.pool import run_cases

    values = (0.095, 0.08, 0.085)                  # 0.75 s (a rupture), then 4 and 4.5 s
    jobs = {f"Ca={v}": (config_from_dict({"capsule": {"Ca": v}}), tmp_path / f"Ca={v}")
            for v in values}

    def interrupt(name, rec):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_cases(client, jobs, on_done=interrupt, progress=False, desc="t",
                  runner=stoppable_run)
    first, other = (json.loads((tmp_path / n / "summary.json").read_text())
                    for n in ("Ca=0.095", "Ca=0.08"))
    assert first["status"] == "completed"
    assert other["status"] == "stopped"          # waited for, it would have completed at 4 s
    assert not (tmp_path / "Ca=0.08" / io.STOP_FILE).exists()
    late = tmp_path / "Ca=0.085"                   # a queued run that began meanwhile: tidy up
    deadline = time.monotonic() + 10.0
    while late.exists() and not (late / "summary.json").exists() and time.monotonic() < deadline:
        (late / io.STOP_FILE).touch() if (late / "config.toml").exists() else None
        time.sleep(0.05)


def test_find_critical_stops_the_runs_the_bracket_has_left(tmp_path, client):
    # two workers; the runs nearer the threshold (0.09) take longer, so 0.08125, started
    # after 0.0875, is left below the bracket when 0.0875 ends: it is stopped, recorded, and
    # its folder holds no STOP file and a resumable run
    res = studies.find_critical(base={}, preset=None, low=0.05, high=0.15, tol=0.01,
                                out_dir=tmp_path, client=client, runner=stoppable_run,
                                progress=False)
    assert res.low < 0.09 <= res.high and res.width <= 0.01
    assert 0.08125 in res.stopped and not any(res.low < v < res.high for v in res.stopped)
    doc = json.loads((tmp_path / "critical.json").read_text())
    assert doc["status"] == "completed" and doc["stopped"] == list(res.stopped)
    status = {r["capsule.Ca"]: r["status"] for r in doc["runs"]}
    assert {v for v, st in status.items() if st == "stopped"} == set(res.stopped)
    assert {v for v, _, _ in res.evaluations} == {v for v, st in status.items()
                                                  if st == "completed"}
    assert not list(tmp_path.glob(f"runs/*/{io.STOP_FILE}"))
    summary = json.loads((tmp_path / "runs" / "Ca=0.08125" / "summary.json").read_text())
    assert summary["status"] == "stopped"
    again = studies.find_critical(base={}, preset=None, low=0.05, high=0.15, tol=0.01,
                                  out_dir=tmp_path, client=client, runner=stoppable_run,
                                  progress=False)
    assert again == res                                 # the finished search, as it stands


def fake_run_with_onset(config, out_dir, *, resume, progress):
    """fake_run, undamaged below Ca = 0.0712."""
    rec = fake_run(config, out_dir, resume=resume, progress=progress)
    if config.capsule.Ca < 0.0712:
        rec.summary.update(state="undamaged", d_max=0.0)
        (Path(out_dir) / "summary.json").write_text(json.dumps(rec.summary))
    return rec


def test_find_critical_with_the_damage_criterion_records_it(tmp_path, client):
    res = studies.find_critical(base={}, preset=None, low=0.05, high=0.15, tol=0.01,
                                out_dir=tmp_path, client=client, runner=fake_run_with_onset,
                                progress=False, criterion="damaged")
    assert res.low < 0.0712 <= res.high and res.width <= 0.01
    doc = json.loads((tmp_path / "critical.json").read_text())
    assert doc["criterion"] == "damaged" and doc["bracket"] == [res.low, res.high]
    with pytest.raises(ValueError, match="criterion: 'torn'"):
        studies.find_critical(base={}, preset=None, low=0.05, high=0.15, out_dir=tmp_path / "x",
                              client=client, runner=fake_run, progress=False, criterion="torn")
    assert not (tmp_path / "x").exists()


def test_find_critical_end_point_and_failure_reports(tmp_path, client):
    base = {"squirmer": {"beta": 5.0}}        # threshold 0.1734: above --high
    with pytest.raises(studies.BracketError, match="high end 0.15 does not rupture"):
        studies.find_critical(base=base, preset=None, low=0.05, high=0.15, out_dir=tmp_path / "a",
                            client=client, runner=fake_run, progress=False)
    doc = json.loads((tmp_path / "a" / "critical.json").read_text())
    assert doc["status"] == "failed" and "does not rupture" in doc["message"]
    with pytest.raises(studies.CriticalRunFailed, match="Ca=0.077: FloatingPointError: diverged"):
        studies.find_critical(base={}, preset=None, low=0.077, high=0.15, out_dir=tmp_path / "b",
                            client=client, runner=fake_run, progress=False)
    with pytest.raises(ValueError, match="capsule.Ca = -0.1"):
        studies.find_critical(base={}, preset=None, low=-0.1, high=0.15, out_dir=tmp_path / "c",
                            client=client, runner=fake_run, progress=False)
    assert not (tmp_path / "c").exists()


# ---------------------------------------------------------------------------
# end to end: ``capswim critical`` on a cheap case, checked by a scan
# ---------------------------------------------------------------------------
# The cheap case of conftest.py: a capsule alone in shear, Ca_0 between 0.1 and 0.2.

@pytest.mark.e2e
def test_critical_command_brackets_what_a_scan_confirms(tmp_path, capsys, cheap_shear_case):
    from capswim.cli import main

    (tmp_path / "cheap.toml").write_text(cheap_shear_case)
    out = tmp_path / "crit"
    args = ["critical", str(tmp_path / "cheap.toml"), "--low", "0.05", "--high", "0.3",
            "--tol", "0.05", "--workers", "2", "--out", str(out), "--quiet"]
    assert main(args) == 0
    printed = capsys.readouterr().out
    doc = json.loads((out / "critical.json").read_text())
    lo, hi = doc["bracket"]
    assert doc["status"] == "completed" and hi - lo <= 0.05
    assert f"{lo!r} < Ca_0 <= {hi!r}" in printed
    # the eager schedule on two workers: the ends, then bisection (0.25 -> 0.125 -> 0.0625
    # -> 0.03125: 3 values) with a second value in the widest gap a run in progress leaves
    # (which values depends on which run ends first; at most the 7 of a full bisection tree)
    assert doc["schedule"] == "eager" and 5 <= len(doc["runs"]) <= 9
    for r in doc["runs"]:
        assert (r["state"] == "ruptured") == (r["capsule.Ca"] >= hi), r
        assert (out / "runs" / r["name"] / "summary.json").exists()

    # an independent scan on another grid
    (tmp_path / "scan.toml").write_text('base = "cheap.toml"\n[vary]\n'
                                        '"capsule.Ca" = {start = 0.1, stop = 0.2, step = 0.02}\n')
    assert main(["sweep", str(tmp_path / "scan.toml"), "--out", str(tmp_path / "scan"),
                 "--workers", "2", "--quiet"]) == 0
    scan = studies.read_results(tmp_path / "scan")
    assert len(scan) == 6
    for r in scan:
        ca, ruptured = r["capsule.Ca"], r["state"] == "ruptured"
        if ca <= lo:
            assert not ruptured, r
        if ca >= hi:
            assert ruptured, r
    # the volume drift of each case is in results.csv; none is large enough to be flagged
    assert all(isinstance(r["volume_drift"], float) and 0 < abs(r["volume_drift"]) < 0.05
               for r in scan), [r["volume_drift"] for r in scan]
    assert "enclosed volume" not in capsys.readouterr().err
    scan_lo = max(r["capsule.Ca"] for r in scan if r["state"] != "ruptured")
    scan_hi = min(r["capsule.Ca"] for r in scan if r["state"] == "ruptured")
    assert scan_lo < scan_hi and max(lo, scan_lo) < min(hi, scan_hi)

    # re-running reuses every run (nothing recomputed)
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("runs/*/summary.json")}
    assert main(args) == 0
    assert {p: p.stat().st_mtime_ns for p in out.glob("runs/*/summary.json")} == stamps
    assert json.loads((out / "critical.json").read_text())["bracket"] == [lo, hi]

    # ends that do not bracket: exit 2 with the reason (runs reused again),
    # and the finished search's critical.json is kept
    capsys.readouterr()
    upper = max(r["capsule.Ca"] for r in doc["runs"] if r["capsule.Ca"] < 0.3)
    bad = ["critical", str(tmp_path / "cheap.toml"), "--low", repr(upper), "--high", "0.3",
           "--workers", "2", "--out", str(out), "--quiet"]
    assert main(bad) == 2
    assert f"capswim: error: low end {upper!r} already ruptures" in capsys.readouterr().err
    assert {p: p.stat().st_mtime_ns for p in out.glob("runs/*/summary.json")} == stamps
    assert json.loads((out / "critical.json").read_text()) == doc
    rounds = {r["capsule.Ca"]: r["round"] for r in doc["runs"]}
    assert rounds[0.05] == rounds[0.3] == 0 and sorted(rounds.values())[2] == 1
