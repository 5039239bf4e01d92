"""Batch parameter studies (ocp.study, ocp.executors): checking the study file before anything runs, failed
cases that do not stop a study, equal metrics from every executor, resuming an interrupted study."""

import csv
import io
import json
import math
import os
import signal
import subprocess
import sys
import time

import pytest

from model.batch import BATCH_SIZE
from model.errors import InputError
from model.simulate import DriveSignal
from ocp import study as st
from ocp import study_cases
from ocp.executors import Progress
from ocp.study_results import code_fingerprint, read_results
from ocp.study_run import plan_chunks, run_study

# a short slew on a 1-mode linear model: each simulation takes a few hundredths of a second
BASE = """
base = "em-cantilever"
[set]
"model.modes" = 1
"model.shortening" = "none"
[slew]
angle_deg = 30.0
time = 1.0
[simulate]
compiled = false
"""


def write(tmp_path, text, name="s.toml"):
    path = tmp_path / name
    path.write_text(BASE + text)
    return path


GRID = """
[sweep]
kind = "grid"
[sweep.params]
"payload.mass" = [0.0, 0.2]
"root.K_e" = [10.0, "inf"]
[tasks]
run = ["rigid", "zv"]
"""


def metrics(rows):
    return [{k: v for k, v in r.items() if "wall_time" not in k} for r in rows]


@pytest.mark.parametrize("text, key", [
    ('[sweep.params]\n"arm.EJ" = [1.0]\n', "'arm.EJ'"),
    ('[sweep.params]\n"rotor.K_e" = [1.0]\n', "'rotor.K_e'"),
    ('[sweep.params]\n"arm.EI" = [70.0]\n[tasks]\nrun = ["rigid", "flying"]\n', "'flying'"),
    ('[sweep.params]\n"arm.EI" = [70.0]\n[tasks]\nrun = ["rigid"]\nrunn = 1\n', "[tasks].runn"),
    ('[colour]\nred = 1\n[sweep.params]\n"arm.EI" = [70.0]\n', "study key 'colour'"),
    ('[sweep]\nkind = "lhs"\nsamples = 4\n[sweep.params]\n"arm.EI" = [70.0, 60.0]\n', "'arm.EI'"),
    ('[sweep]\nkind = "random"\n[sweep.params]\n"arm.EI" = [60.0, 70.0]\n', "[sweep].samples"),
    ('[sweep]\nkind = "sobol"\n[sweep.params]\n"arm.EI" = [60.0]\n', "[sweep].kind"),
    ('[sweep.params]\n"arm.EI" = 70.0\n', "'arm.EI'"),
])
def test_unknown_field_task_or_malformed_sweep_is_an_input_error_naming_the_key(tmp_path, text, key):
    with pytest.raises(InputError) as err:
        st.load_study(write(tmp_path, text))
    assert key in str(err.value)


def test_a_study_error_stops_before_anything_runs(tmp_path):
    path = write(tmp_path, '[sweep.params]\n"arm.EI" = [70.0]\n[tasks]\nrun = ["rigid", "flying"]\n')
    out = tmp_path / "out"
    run = subprocess.run([sys.executable, "-m", "ocp.cli", "study", str(path), "--out", str(out)],
                         capture_output=True, text=True)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [
        "flexarm: error: [tasks].run: unknown task 'flying' (known: rigid, zv, zvd, ei, mzv, ei2, optimal)"]
    assert not out.exists()


def test_invalid_physics_value_is_a_failed_case_and_the_others_complete(tmp_path):
    study = st.load_study(write(tmp_path, '[sweep.params]\n"root.K_e" = [-1, 10.0, "inf"]\n[tasks]\nrun=["rigid"]\n'))
    run = run_study(study, tmp_path / "out", workers=1, progress=False, figures=False)
    rows = read_results(run.results)
    assert [r["status"] for r in rows] == ["failed", "ok", "ok"]
    assert rows[0]["message"] == "root.K_e = -1.0: must be > 0"
    assert rows[0]["rigid.residual_amplitude"] == ""
    assert all(float(r["rigid.residual_amplitude"]) > 0 for r in rows[1:])
    assert (run.computed, run.failed, run.skipped) == (3, 1, 0)


def test_grid_cases_ids_and_columns(tmp_path):
    study = st.load_study(write(tmp_path, GRID))
    cases = study.cases()
    assert [c.as_dict() for c in cases] == [{"payload.mass": 0.0, "root.K_e": 10.0}, {"payload.mass": 0.0, "root.K_e": "inf"},
                                            {"payload.mass": 0.2, "root.K_e": 10.0}, {"payload.mass": 0.2, "root.K_e": "inf"}]
    assert len({c.case_id for c in cases}) == 4
    assert [c.case_id for c in st.load_study(write(tmp_path, GRID)).cases()] == [c.case_id for c in cases]
    other = st.load_study(write(tmp_path, GRID.replace('"zv"]', '"zvd"]')))   # other tasks: other ids
    assert not {c.case_id for c in other.cases()} & {c.case_id for c in cases}
    cols = study.columns()
    assert cols[:8] == ["case_id", "index", "payload.mass", "root.K_e", "status", "message", "wall_time_s", "f1_hz"]
    assert "rigid.current_peak_hz" in cols and "zv.residual_amplitude" in cols


def test_random_and_lhs_samples_lie_in_their_ranges_and_repeat_with_the_seed(tmp_path):
    for kind in ("random", "lhs"):
        text = f'[sweep]\nkind = "{kind}"\nsamples = 8\nseed = 3\n[sweep.params]\n"arm.EI" = [60.0, 90.0]\n' \
               '"payload.mass" = [0.0, 0.5]\n'
        a, b = (st.load_study(write(tmp_path, text)).cases() for _ in range(2))
        assert [c.values for c in a] == [c.values for c in b]
        ei = sorted(c.as_dict()["arm.EI"] for c in a)
        assert len(a) == 8 and 60 <= ei[0] and ei[-1] <= 90
        if kind == "lhs":   # one sample in each eighth of the range
            assert [int((v - 60) / 30 * 8) for v in ei] == list(range(8))


def test_cases_sharing_a_model_structure_share_a_chunk(tmp_path):
    """EI, hub inertia and motor parameters are inputs p of one Function; payload mass changes mode shapes."""
    study = st.load_study(write(tmp_path, '[sweep.params]\n"payload.mass" = [0.0, 0.2]\n'
                                          '"arm.EI" = [60.0, 70.0, 80.0]\n"motor.R_a" = [1.0, 1.5]\n'))
    chunks = plan_chunks(study, study.cases(), workers=1, chunk_size=100)
    assert [len(c) for c, _ in chunks] == [6, 6]
    assert all(len({case.as_dict()["payload.mass"] for case in c}) == 1 for c, _ in chunks)
    assert all(compiled is False for _, compiled in chunks)


def test_a_batched_study_has_executor_independent_batches_of_one_structure(tmp_path):
    """120 cases of one structure: as few batches as BATCH_SIZE allows, of equal sizes, the same for any number
    of workers; with the optimal task (not batched) the chunks stay small, two a worker."""
    study = st.load_study(write(tmp_path, '[sweep.params]\n"arm.EI" = ' + str([60.0 + k / 4 for k in range(120)])
                                + '\n[tasks]\nrun = ["rigid", "ei"]\n'))
    assert study_cases.batched(study)
    n = math.ceil(120 / BATCH_SIZE)
    for workers in (1, 2, 7):
        sizes = [len(c) for c, _ in plan_chunks(study, study.cases(), workers)]
        assert len(sizes) == n and sum(sizes) == 120 and max(sizes) <= BATCH_SIZE and max(sizes) - min(sizes) <= 1
    mixed = st.load_study(write(tmp_path, '[sweep.params]\n"arm.EI" = [60.0, 70.0, 80.0, 90.0]\n'
                                          '[tasks]\nrun = ["rigid", "optimal"]\n'))
    assert not study_cases.batched(mixed)
    assert [len(c) for c, _ in plan_chunks(mixed, mixed.cases(), workers=2)] == [1, 1, 1, 1]


def close(batched: dict, alone: dict, study) -> bool:
    """Metrics of one case batched and alone agree within what the integration tolerance resolves on this small
    scene (rtol 1e-6, atol 1e-8; test_batch.py measures the runs' errors): residual amplitudes to 1e-6 m (10x the
    ~1e-7 m tip-deflection error), angles to 10 rtol theta_T (the hub angle's error is up to ~rtol theta_T),
    peaks and frequencies to 1e-3 relative, flags exactly. A ZV residual of 2e-7 m is thus only resolved to ~50 %,
    and the frequency of a residual below the 1e-6 m resolution (the drive-tuned ZV leaves ~1e-8 m) is noise."""
    for key, a in alone.items():
        b = batched[key]
        if "wall_time" in key or a == b:
            continue
        task = key.partition(".")[0]
        if key.endswith("frequency_hz") and float(alone[f"{task}.residual_amplitude"]) < 1e-6:
            continue
        a, b = float(a), float(b)
        if "residual_amplitude" in key:
            ok = abs(a - b) <= 1e-6
        elif "angle_error" in key:
            ok = abs(a - b) <= 10 * study.simulate["rtol"] * study.theta_T
        else:
            ok = abs(a - b) <= 1e-3 * abs(a)
        if not ok:
            return False
    return True


def test_a_case_failing_its_batch_fails_alone_and_the_others_complete(tmp_path, monkeypatch):
    """A designed signal the integrator rejects (x 1e300) fails the batch of its task (rigid); that task is
    simulated again case by case: the case is recorded failed with the message it gets alone, the others get
    exactly their metrics alone (chunk_size = 1: no batching), and the other task (zv, batched) agrees with them
    within the integration tolerance."""
    study = st.load_study(write(tmp_path, '[sweep.params]\n"arm.EI" = [60.0, 70.0, 80.0, 90.0]\n'
                                          '[tasks]\nrun = ["rigid", "zv"]\n'))
    design = study_cases._design_signal

    def overdriven(study, scene, task):
        signal = design(study, scene, task)
        if task == "rigid" and scene.arm.EI == 70.0:
            return DriveSignal(signal.t, signal.values * 1e300, signal.hold, signal.names)
        return signal

    monkeypatch.setattr(study_cases, "_design_signal", overdriven)
    runs = {label: read_results(run_study(study, tmp_path / label, workers=1, progress=False, figures=False,
                                          chunk_size=size).results)
            for label, size in (("batched", None), ("alone", 1))}
    batched, alone = runs["batched"], runs["alone"]
    assert [r["status"] for r in batched] == ["ok", "failed", "ok", "ok"]
    assert batched[1]["message"] == alone[1]["message"]
    assert batched[1]["message"].startswith("rigid: simulation failed: integrator failed in [0, 1] s")
    assert batched[1]["rigid.residual_amplitude"] == "" and batched[1]["zv.residual_amplitude"] != ""
    assert all(close(b, a, study) for b, a in zip(batched, alone))
    assert batched[0]["rigid.residual_amplitude"] == alone[0]["rigid.residual_amplitude"]   # simulated alone
    assert batched[0]["zv.residual_amplitude"] != alone[0]["zv.residual_amplitude"]         # batched


def test_serial_processes_and_dask_give_the_same_metrics(tmp_path):
    pytest.importorskip("distributed")
    study = st.load_study(write(tmp_path, GRID))
    runs = {}
    for label, kw in (("serial", {"workers": 1}), ("processes", {"workers": 2}), ("dask", {"dask": "local:2"})):
        run = run_study(study, tmp_path / label, progress=False, figures=False, **kw)
        assert run.executor == label and run.computed == 4 and run.failed == 0
        runs[label] = metrics(read_results(run.results))
    assert runs["serial"] == runs["processes"] == runs["dask"]
    assert all(r["status"] == "ok" for r in runs["serial"])


def test_resume_after_a_partial_run_computes_only_the_remaining_cases(tmp_path):
    study = st.load_study(write(tmp_path, GRID))
    out = tmp_path / "out"
    first = run_study(study, out, workers=1, progress=False, figures=False, max_cases=3)
    assert (first.computed, first.skipped) == (3, 0)
    done = [r["case_id"] for r in read_results(out / "results.csv")]
    with open(out / "results.csv", "a") as fh:     # an interruption in the middle of writing a row
        fh.write("deadbeef,3,0.2,inf,o")
    second = run_study(study, out, workers=1, progress=False, figures=True)
    assert (second.total, second.skipped, second.computed) == (4, 3, 1)
    with open(out / "results.csv", newline="") as fh:
        raw = list(csv.DictReader(fh))
    assert len(raw) == 4 and len({r["case_id"] for r in raw}) == 4
    assert [r["case_id"] for r in raw[:3]] == done
    assert {c.case_id for c in study.cases()} == {r["case_id"] for r in raw}
    third = run_study(study, out, workers=1, progress=False, figures=False)
    assert (third.skipped, third.computed) == (4, 0)
    assert (out / "study.json").exists() and (out / "figures" / "residual_amplitude.png").exists()


def test_killed_study_resumes_without_recomputing_finished_cases(tmp_path):
    """Three model structures (payload mass) of four cases: three batches, whose rows arrive four at a time."""
    text = '[sweep.params]\n"payload.mass" = [0.0, 0.1, 0.2]\n"arm.EI" = [50.0, 65.0, 80.0, 95.0]\n' \
           '[tasks]\nrun = ["rigid", "zv", "zvd", "ei"]\n'
    path = write(tmp_path, text)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "ocp.cli", "study", str(path), "--out", str(out), "--workers", "1",
                             "--no-figures", "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    results = out / "results.csv"
    deadline = time.time() + 60
    while time.time() < deadline and proc.poll() is None:
        if results.exists() and results.read_text().count("\n") >= 3:     # header + 2 rows
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    before = read_results(results)
    assert 2 <= len(before) < 12, "the study finished before it could be killed: make its cases slower"
    study = st.load_study(path)
    run = run_study(study, out, workers=1, progress=False, figures=False)
    assert (run.skipped, run.computed) == (len(before), 12 - len(before))
    after = read_results(results)
    assert len(after) == 12 and all(r["status"] == "ok" for r in after)
    assert {r["case_id"]: r for r in after if r["case_id"] in {b["case_id"] for b in before}} == \
        {b["case_id"]: b for b in before}


def test_results_of_another_study_in_the_same_folder_are_refused(tmp_path):
    out = tmp_path / "out"
    run_study(st.load_study(write(tmp_path, '[sweep.params]\n"arm.EI" = [70.0]\n')), out, workers=1,
              progress=False, figures=False)
    with pytest.raises(InputError, match="different study"):
        run_study(st.load_study(write(tmp_path, '[sweep.params]\n"hub.mass" = [3.0]\n')), out, workers=1,
                  progress=False, figures=False)


def test_study_json_records_the_code_and_results_of_other_code_are_not_extended(tmp_path):
    study = st.load_study(write(tmp_path, '[sweep.params]\n"arm.EI" = [70.0, 80.0]\n'))
    out = tmp_path / "out"
    run_study(study, out, workers=1, progress=False, figures=False, max_cases=1)
    record = json.loads((out / "study.json").read_text())
    assert record["code"] == json.loads(json.dumps(code_fingerprint()))
    assert record["code"]["defaults"]["simulate"] == st.SIMULATE_DEFAULTS
    record["code"]["digest"] = "0123456789abcdef"      # as if another version of flexarm had made the first row
    (out / "study.json").write_text(json.dumps(record))
    with pytest.raises(InputError, match="made by other code"):
        run_study(study, out, workers=1, progress=False, figures=False)

def test_optimal_task_records_solver_status_and_verification(tmp_path):
    text = '[sweep.params]\n"arm.EI" = [75.0]\n[tasks]\nrun = ["rigid", "optimal"]\n[optimal]\nK = 200\nverify_result = false\n'
    path = tmp_path / "o.toml"
    path.write_text(BASE.replace("time = 1.0", "time = 2.0") + text)
    run = run_study(st.load_study(path), tmp_path / "out", workers=1, progress=False, figures=False)
    row = read_results(run.results)[0]
    assert row["status"] == "ok", row["message"]
    assert row["optimal.status"] == "Solve_Succeeded" and int(row["optimal.iterations"]) > 0
    assert row["optimal.solver"] == "fatrop" and row["optimal.note"] == ""     # no fallback, no refinement
    assert float(row["optimal.residual_amplitude"]) < 0.2 * float(row["rigid.residual_amplitude"])


def test_optimal_task_compiles_from_its_own_case_threshold(tmp_path, monkeypatch):
    """The optimal task's threshold (20 cases of one model structure) is its own, not the simulations' (40): 20
    cases of one structure (EI is a parameter of its Functions) compile the NLP's stage derivatives when a C
    compiler exists; 19, or 20 of 20 structures (payload mass changes the mode shapes), use only a cached library."""
    assert st.OPTIMAL_COMPILE_MIN_CASES == 20 < st.COMPILE_MIN_CASES

    def study_of(n, field="arm.EI", start=60.0, step=1.0):
        values = ", ".join(str(start + step * i) for i in range(n))
        study = st.load_study(write(tmp_path, f'[sweep.params]\n"{field}" = [{values}]\n[tasks]\nrun = ["optimal"]\n'))
        assert study.n_cases == n
        return study

    def mode(study):
        return study_cases.optimal_compile_mode(study, st.case_scene(study, study.cases()[0]))

    monkeypatch.setattr(study_cases, "compiler", lambda: "cc")
    assert mode(study_of(20)) is True
    assert mode(study_of(19)) == "auto"
    assert mode(study_of(20, "payload.mass", 0.0, 0.01)) == "auto"
    monkeypatch.setattr(study_cases, "compiler", lambda: None)
    assert mode(study_of(20)) == "auto"


# 1-mode optimal slews at K = 40 without their verification: each case is 1-3 s of building, solving, simulating
OPTIMAL_STUDY = """
base = "em-Ke0.2"
[set]
"model.modes" = 1
[slew]
angle_deg = 45.0
time = 3.0
vmax = 24.0
imax = 10.0
[sweep.params]
"payload.mass" = [0.0, 0.1]
[tasks]
run = ["optimal"]
[optimal]
K = 40
verify_result = false
"""


def assert_all_ok(rows, solver, note=""):
    assert len(rows) == 2 and all(r["status"] == "ok" for r in rows), [r["message"] for r in rows]
    assert all(r["optimal.status"] == "Solve_Succeeded" and r["optimal.solver"] == solver for r in rows)
    assert all(note in r["optimal.note"] and bool(r["optimal.note"]) == bool(note) for r in rows)


@pytest.mark.slow
def test_optimal_cases_run_on_a_local_dask_cluster(tmp_path):
    """Dask's worker processes are daemonic: fatrop's time cap must fork without multiprocessing there."""
    pytest.importorskip("distributed")
    path = tmp_path / "o.toml"
    path.write_text(OPTIMAL_STUDY)
    run = run_study(st.load_study(path), tmp_path / "out", dask="local:2", progress=False, figures=False)
    assert (run.executor, run.computed, run.failed) == ("dask", 2, 0)
    assert_all_ok(read_results(run.results), "fatrop")


@pytest.fixture
def dask_cli_cluster(tmp_path):
    """A scheduler and a worker of two single-threaded processes started with the ``dask`` commands on the
    loopback interface; yields the scheduler address; both process groups are killed at the end."""
    distributed = pytest.importorskip("distributed")
    dask = [sys.executable, "-m", "dask"]        # the ``dask`` command of this interpreter
    info = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([*dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(info)], start_new_session=True,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.time() + 60
        while not (info.exists() and info.stat().st_size) and time.time() < deadline:
            time.sleep(0.1)
        address = json.loads(info.read_text())["address"]
        procs.append(subprocess.Popen([*dask, "worker", address, "--nworkers", "2", "--nthreads", "1", "--host",
                                       "127.0.0.1", "--no-dashboard", "--death-timeout", "30",
                                       "--local-directory", str(tmp_path / "workers")], start_new_session=True,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        with distributed.Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
        yield address
    finally:
        for proc in reversed(procs):         # each started in its own session: its group holds its nannies, workers
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait()


@pytest.mark.slow
def test_optimal_cases_run_on_a_cluster_of_the_dask_commands_with_the_time_cap(tmp_path, dask_cli_cluster):
    """``flexarm study --dask ADDRESS`` on a ``dask scheduler`` / ``dask worker`` cluster: every case ok with
    fatrop; with a 1 ms time cap every fatrop solve is stopped in the worker and Ipopt solves instead."""
    for label, extra, solver, note in (("fatrop", "", "fatrop", ""),
                                       ("capped", "fatrop_time_cap = 0.001\n", "ipopt",
                                        "fatrop's process was stopped at the 0.001 s time cap")):
        path = tmp_path / f"{label}.toml"
        path.write_text(OPTIMAL_STUDY + extra)
        out = tmp_path / label
        proc = subprocess.run([sys.executable, "-m", "ocp.cli", "study", str(path), "--out", str(out), "--dask",
                               dask_cli_cluster, "--no-figures", "--quiet"], capture_output=True, text=True,
                              timeout=300)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert "2 computed (0 failed)" in proc.stdout and "with dask" in proc.stdout
        assert_all_ok(read_results(out / "results.csv"), solver, note)


def test_progress_line_shows_done_failures_and_time_left():
    buf = io.StringIO()
    bar = Progress(4, skipped=2, stream=buf)
    bar.update(False)
    bar.update(True)
    bar.update(False)
    bar.update(False)
    last = buf.getvalue().strip().splitlines()[-1]
    assert "4/4 (2 done before), 1 failed" in last and "cases/s" in last and "0:00:00 left" in last
