"""SIGTERM (pre-emption) and SIGINT (Ctrl-C) end a run at the next safe point with a checkpoint
and a message saying how to resume; the resumed run continues from it."""

import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from optionrl.apps.train import compose_config, run
from optionrl.train import checkpointing, signals
from optionrl.train import trainer as trainer_module
from optionrl.train.checkpoint import load_checkpoint, save_checkpoint
from optionrl.train.checkpointing import RunAborted
from optionrl.train.signals import GracefulStop, StopNow

LONG_TINY = ["experiment=tiny", "eval.every=0", "total_frames=1_000_000", "checkpoint.every=1000"]


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_stop_signal_ends_with_a_checkpoint_and_a_resume_hint(tmp_path, signum):
    run_dir = tmp_path / "run"
    # checkpoint.every=1000: without the graceful stop no checkpoint would exist after the kill;
    # max_iterations=1 in a first invocation gives the file to wait for
    cmd = [sys.executable, "-m", "optionrl.apps.train", *LONG_TINY, f"run_dir={run_dir}"]
    subprocess.run([*cmd, "max_iterations=1"], check=True, capture_output=True, timeout=300)
    child = subprocess.Popen(
        [*cmd, "resume=auto"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    log = run_dir / "logs" / "optionrl" / "scalars" / "stage.csv"
    deadline = time.monotonic() + 240
    while len(log.read_text().splitlines()) < 3:  # training has resumed and gone on
        assert child.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    os.kill(child.pid, signum)
    out, err = child.communicate(timeout=120)
    assert child.returncode == 128 + signum, err[-2000:]
    message = out + err  # Hydra's job logging writes to stdout
    assert f"stopped by {signal.Signals(signum).name}" in message and "resume=" in message
    state = load_checkpoint(run_dir / "checkpoints" / "last.pt")
    logged = [int(row.split(",")[0]) for row in log.read_text().splitlines()]
    assert state["counters"]["frames"] == logged[-1] > 64  # nothing logged is lost


# ---------------------------------------------------------------------------- GracefulStop itself
def deliver(signum):
    """Send ``signum`` to this process and let its Python handler run."""
    os.kill(os.getpid(), signum)
    time.sleep(0.01)  # (the handler runs at the next bytecode after delivery)


def test_a_repeat_within_the_grace_window_is_the_same_stop(caplog):
    with GracefulStop() as stop:
        deliver(signal.SIGINT)
        deliver(signal.SIGINT)  # a key bounce, or one signal delivered twice
        deliver(signal.SIGINT)
    assert stop.signal == signal.SIGINT and stop.immediate is None
    repeats = [r for r in caplog.records if "taken as the same stop" in r.getMessage()]
    assert len(repeats) == 1  # logged once


def test_a_later_second_signal_stops_at_once(monkeypatch):
    monkeypatch.setattr(signals, "REPEAT_GRACE_S", 0.0)
    with GracefulStop() as stop:
        deliver(signal.SIGTERM)
        with pytest.raises(StopNow) as raised:
            deliver(signal.SIGINT)
        deliver(signal.SIGINT)  # once stopping at once, further signals are ignored
    assert raised.value.signum == signal.SIGINT and stop.immediate == signal.SIGINT


def test_the_first_signal_says_what_a_second_one_loses(caplog):
    with GracefulStop(lost=lambda: "the training since checkpoint c.pt (64 frames)"):
        deliver(signal.SIGTERM)
    (warning,) = [r.getMessage() for r in caplog.records if "SIGTERM received" in r.getMessage()]
    assert "stops at once and loses the training since checkpoint c.pt (64 frames)" in warning
    assert f"more than {signals.REPEAT_GRACE_S:.1f} s after this one" in warning


def test_a_second_signal_during_a_deferred_block_waits_for_its_end(monkeypatch):
    monkeypatch.setattr(signals, "REPEAT_GRACE_S", 0.0)
    done = []
    with GracefulStop() as stop:
        deliver(signal.SIGINT)
        with pytest.raises(StopNow), stop.deferred():
            deliver(signal.SIGINT)
            done.append("the write completed")
    assert done == ["the write completed"]


def test_a_repeat_as_the_stopped_context_exits_is_still_the_same_stop(caplog):
    # the run stopped and its context exits within the first signal's grace period: the exit
    # waits for the period to end with the handlers in place, so a repeat arriving then is
    # logged as the same stop instead of reaching the previous handler (a KeyboardInterrupt)
    before = signal.getsignal(signal.SIGINT)
    repeat = threading.Timer(0.1, os.kill, (os.getpid(), signal.SIGINT))
    start = time.monotonic()
    with GracefulStop() as stop:
        deliver(signal.SIGINT)
        repeat.start()
    repeat.join()
    assert time.monotonic() - start >= signals.REPEAT_GRACE_S - 0.05
    assert stop.signal == signal.SIGINT and stop.immediate is None
    assert any("taken as the same stop" in r.getMessage() for r in caplog.records)
    assert signal.getsignal(signal.SIGINT) is before


def test_handlers_are_restored():
    before = signal.getsignal(signal.SIGINT)
    with GracefulStop():
        assert signal.getsignal(signal.SIGINT) is not before
    assert signal.getsignal(signal.SIGINT) is before


# ---------------------------------------------------------------------------- in the trainer
def test_a_second_signal_while_a_checkpoint_is_written_lets_the_write_complete(
    tmp_path, monkeypatch
):
    monkeypatch.setattr(signals, "REPEAT_GRACE_S", 0.0)
    writes = []

    def signalled_save(path, state):  # both signals arrive in the middle of the 2nd write
        writes.append(state["counters"]["frames"])
        if len(writes) == 2:
            deliver(signal.SIGINT)
            deliver(signal.SIGINT)
        return save_checkpoint(path, state)

    monkeypatch.setattr(checkpointing, "save_checkpoint", signalled_save)
    overrides = [*LONG_TINY, "checkpoint.every=1", f"run_dir={tmp_path}"]
    with pytest.raises(RunAborted) as raised:
        run(compose_config(overrides), overrides=overrides)
    assert raised.value.exit_code == 128 + signal.SIGINT
    last = tmp_path / "checkpoints" / "last.pt"
    assert writes == [64, 128]
    assert load_checkpoint(last)["counters"]["frames"] == 128  # the write completed
    message = str(raised.value)
    assert message.startswith("Second SIGINT: the run stopped at once.")
    assert f"Nothing trained is lost: the last good checkpoint {last} holds all 128" in message
    assert f"`optionrl-train resume={last}`" in message


def test_a_second_signal_between_checkpoints_names_what_is_lost(tmp_path, monkeypatch):
    monkeypatch.setattr(signals, "REPEAT_GRACE_S", 0.0)
    learned = []
    real_learn = trainer_module.Trainer.learn

    def signalled_learn(self, batch):  # the 3rd batch (at 192 frames): 2 after the checkpoint
        learned.append(self.frames)
        if len(learned) == 3:
            deliver(signal.SIGTERM)
            deliver(signal.SIGTERM)
        return real_learn(self, batch)

    monkeypatch.setattr(trainer_module.Trainer, "learn", signalled_learn)
    overrides = [*LONG_TINY, "checkpoint.every=1", f"run_dir={tmp_path}", "max_iterations=1"]
    run(compose_config(overrides), overrides=overrides)  # a checkpoint at 64 frames
    overrides = [*LONG_TINY, f"run_dir={tmp_path}", "resume=auto"]
    with pytest.raises(RunAborted) as raised:
        run(compose_config(overrides), overrides=overrides)
    assert raised.value.exit_code == 128 + signal.SIGTERM
    last = tmp_path / "checkpoints" / "last.pt"
    assert load_checkpoint(last)["counters"]["frames"] == 64  # the last good one, intact
    assert str(raised.value) == (
        "Second SIGTERM: the run stopped at once. The training since the last good checkpoint "
        f"is lost (the run was at 192 frames, checkpoint {last} holds 64); continue from it "
        f"with `optionrl-train resume={last}` (or resume=auto with the same run_dir)."
    )


# ---------------------------------------------------------------------------- the app
def start_long_run(run_dir, *overrides):
    """A tiny run of 4096-frame batches (seconds each) with a checkpoint at 4096 frames, resumed
    and going on without checkpoints; returns the child once its first resumed batch is
    logged (a batch has just started)."""
    cmd = [sys.executable, "-m", "optionrl.apps.train", *LONG_TINY, f"run_dir={run_dir}"]
    cmd += ["collector.frames_per_batch=4096", *overrides]
    subprocess.run([*cmd, "max_iterations=1"], check=True, capture_output=True, timeout=120)
    child = subprocess.Popen(
        [*cmd, "resume=auto"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    log = run_dir / "logs" / "optionrl" / "scalars" / "stage.csv"
    deadline = time.monotonic() + 120
    while len(log.read_text().splitlines()) < 2:
        assert child.poll() is None and time.monotonic() < deadline
        time.sleep(0.02)
    return child


@pytest.mark.slow
def test_app_second_sigint_exits_130_with_one_paragraph_and_no_traceback(tmp_path):
    child = start_long_run(tmp_path)
    child.send_signal(signal.SIGINT)
    time.sleep(2 * signals.REPEAT_GRACE_S)
    child.send_signal(signal.SIGINT)
    out, err = child.communicate(timeout=60)
    assert child.returncode == 130, err[-3000:]
    assert "Traceback" not in out + err
    last = tmp_path / "checkpoints" / "last.pt"
    (line,) = [x for x in (out + err).splitlines() if "Second SIGINT" in x]
    assert "the run stopped at once. The training since the last good checkpoint is lost" in line
    assert f"checkpoint {last} holds 4096); continue from it with" in line
    assert f"`optionrl-train resume={last}`" in line
    assert load_checkpoint(last)["counters"]["frames"] == 4096


def test_app_a_double_sigint_50_ms_apart_is_one_graceful_stop(tmp_path):
    run_dir = tmp_path / "run"
    cmd = [sys.executable, "-m", "optionrl.apps.train", *LONG_TINY, f"run_dir={run_dir}"]
    child = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    log = run_dir / "logs" / "optionrl" / "scalars" / "stage.csv"
    deadline = time.monotonic() + 120
    while not log.is_file() or len(log.read_text().splitlines()) < 3:
        assert child.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    child.send_signal(signal.SIGINT)
    time.sleep(0.05)
    child.send_signal(signal.SIGINT)
    out, err = child.communicate(timeout=60)
    assert child.returncode == 130, err[-3000:]
    message = out + err
    assert "Traceback" not in message and "Second SIGINT" not in message
    assert message.count("taken as the same stop") == 1 and "stopped by SIGINT" in message
    state = load_checkpoint(run_dir / "checkpoints" / "last.pt")
    logged = [int(row.split(",")[0]) for row in log.read_text().splitlines()]
    assert state["counters"]["frames"] == logged[-1]  # nothing logged is lost
