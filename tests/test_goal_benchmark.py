"""Smoke test of the goal env benchmark's loop-vs-env timer (numbers are printed, not tested)."""

from benchmarks import goal_env
from benchmarks.goal_env import env_fps, loop_and_env, steering_controller


def test_loop_and_env_time_both_sides():
    # experiment=tiny: Four Rooms, 64 frames per iteration; any experiment can be timed.
    rates = loop_and_env("tiny", num_envs=2, iterations=1, steps=2, curriculum="quick")
    assert rates["loop"] > 0 and rates["env"] > 0


def test_env_alone_is_built_like_the_trainers_env():
    # the natively batched snake gets env.num_envs through env.batch_arg, as in build_env
    assert env_fps("snake_quick", num_envs=2, steps=2, processes=1, threads=1) > 0


def test_steering_toward_the_goal_beats_steering_away():
    # theta_g > 0: the goal is to the left; a positive tonic bias turns the snake left.
    kwargs = {"steps": 300, "num_envs": 4, "curriculum": "paper", "randomize": False}
    toward = steering_controller(2.0, [0], **kwargs)
    away = steering_controller(-2.0, [0], **kwargs)
    assert toward[0] > 0.8 and away[0] < 0.3


def test_compare_setups_only_times_the_named_setups_and_one_core(monkeypatch):
    calls = []

    def fake_measure(kind, name, experiment, num_envs, amount):
        calls.append((kind, name))
        fps = {"one_core": 400.0, "multi": 600.0, "multi_overlap": 700.0}[name]
        split = {"collect_s": 1.0, "learn_s": 0.5, "steady_fps": fps} if kind == "loop" else {}
        return {"fps": fps, "peak_rss_mb": 1.0, "other_cores": 0.0} | split

    monkeypatch.setattr(goal_env, "_measure_in_subprocess", fake_measure)
    out = goal_env.compare_setups("snake_ppoc", 8, 1, 1, repeats=1, only=["multi_overlap"])
    assert sorted(calls) == [
        ("env", "multi"),
        ("env", "one_core"),
        ("loop", "multi_overlap"),
        ("loop", "one_core"),
    ]
    assert out["loop_speedup/multi_overlap"] == 700 / 400
    assert out["loop_over_env/multi_overlap"] == 700 / 600  # env alone on the same cores
    assert out["loop_fps_all_cores_overlap"] == 700 and "loop_fps_all_cores" not in out
