"""The local launcher: parallel limit, logs, exit status and per-process CPU time."""

import sys

from autoint_cli.jobs import Job, run_jobs


def test_jobs_run_in_order_within_the_limit_with_logs_status_and_cpu_time(tmp_path):
    burn = "import time\nt = time.process_time()\nwhile time.process_time() - t < 0.3: pass\n"
    jobs = [
        Job("burn", [sys.executable, "-c", burn + "print('burnt')"], tmp_path / "burn.log"),
        Job(
            "fail",
            [sys.executable, "-c", "import sys; print('oops'); sys.exit(3)"],
            tmp_path / "logs" / "fail.log",
        ),  # fmt: skip
        Job(
            "threads",
            [sys.executable, "-c", "import os; print(os.environ['OMP_NUM_THREADS'])"],
            tmp_path / "threads.log",
            threads=3,
        ),  # fmt: skip
    ]
    running, most, started = [], [0], []

    def on_start(job):
        running.append(job.name)
        started.append(job.name)
        most[0] = max(most[0], len(running))

    done = run_jobs(jobs, 2, on_start, lambda f: running.remove(f.job.name), poll_seconds=0.05)
    assert started == ["burn", "fail", "threads"] and most[0] == 2
    by = {f.job.name: f for f in done}
    assert by["fail"].returncode == 3 and by["burn"].returncode == 0 == by["threads"].returncode
    assert by["burn"].cpu_seconds >= 0.3 > by["fail"].cpu_seconds
    assert (tmp_path / "burn.log").read_text() == "burnt\n"
    assert (tmp_path / "logs" / "fail.log").read_text() == "oops\n"  # folder made for it
    assert (tmp_path / "threads.log").read_text() == "3\n"


def test_logs_are_appended_not_overwritten(tmp_path):
    log = tmp_path / "a.log"
    log.write_text("before\n")
    run_jobs([Job("a", [sys.executable, "-c", "print('after')"], log)], 1, poll_seconds=0.05)
    assert log.read_text() == "before\nafter\n"
