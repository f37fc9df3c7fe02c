"""StageBehaviour: each stage rule by hand, its plain-data round trip, the executor holding it,
and the collector hooks sending it to workers as data."""

import dataclasses
import json
import pickle
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.data import Bounded

from optionrl.modules import StageBehaviour, build_option_agent, stage_behaviour_of
from optionrl.modules.behaviour import FREE
from optionrl.train.collector_workers import WorkerCollector, stage_behaviours
from optionrl.train.collectors import WorkerHooks

BEHAVIOURS = [
    StageBehaviour(),
    StageBehaviour(termination_enabled=False),
    StageBehaviour(fixed_option=1),
    StageBehaviour(fixed_option=1, termination_enabled=False),
]


def never_called():
    raise AssertionError("the stage overrides this quantity: it must not be computed")


# -- the rules, by hand ---------------------------------------------------------------------


def test_termination_prob_by_hand():
    option = torch.tensor([0, 1, 2, 1])
    head = torch.tensor([0.1, 0.2, 0.3, 0.4])
    free = StageBehaviour().termination_prob(option, lambda: head)
    assert free is head  # no override: the head's beta itself
    off = StageBehaviour(termination_enabled=False).termination_prob(option, never_called)
    assert off.tolist() == [0.0, 0.0, 0.0, 0.0] and off.dtype == torch.get_default_dtype()
    fixed = StageBehaviour(fixed_option=1).termination_prob(option, lambda: head)
    torch.testing.assert_close(fixed, torch.tensor([1.0, 0.2, 1.0, 0.4]))  # 1 for w != w*
    both = StageBehaviour(1, termination_enabled=False).termination_prob(option, never_called)
    assert both.tolist() == [1.0, 0.0, 1.0, 0.0]
    start = torch.tensor([True, False, False, True])  # no option in force: nothing overridden
    at_start = StageBehaviour(fixed_option=1).termination_prob(option, lambda: head, start)
    torch.testing.assert_close(at_start, torch.tensor([0.1, 0.2, 1.0, 0.4]))


def test_option_probs_by_hand():
    probs = torch.tensor([[0.25, 0.75], [0.5, 0.5]])
    assert StageBehaviour().option_probs(lambda: probs, (2,), 2) is probs
    assert StageBehaviour(termination_enabled=False).option_probs(lambda: probs, (2,), 2) is probs
    mass = StageBehaviour(fixed_option=2).option_probs(never_called, (2, 3), 4)
    assert mass.shape == (2, 3, 4) and mass.dtype == torch.get_default_dtype()
    assert (mass[..., 2] == 1).all() and mass.sum().item() == 6.0  # a point mass on w* = 2
    double = StageBehaviour(0).option_probs(never_called, (1,), 2, dtype=torch.float64)
    assert double.dtype == torch.float64 and double.tolist() == [[1.0, 0.0]]


def test_choose_option_by_hand():
    previous = torch.tensor([0, 1, 2])
    drawn = (torch.tensor([2, 2, 0]), torch.tensor([-0.5, -0.1, -1.0]))
    assert StageBehaviour().choose_option(previous, lambda: drawn) is drawn
    option, log_prob = StageBehaviour(fixed_option=1).choose_option(previous, never_called)
    assert option.tolist() == [1, 1, 1] and option.dtype == previous.dtype
    assert log_prob.tolist() == [0.0, 0.0, 0.0]  # a deterministic choice: log 1
    _, log_prob = StageBehaviour(1).choose_option(previous, never_called, torch.float64)
    assert log_prob.dtype == torch.float64


def test_state_value_by_hand():
    q = torch.tensor([[1.0, 5.0, 3.0], [4.0, 2.0, 0.0]])
    assert StageBehaviour().state_value(q, lambda: q.max(-1).values).tolist() == [5.0, 4.0]
    off = StageBehaviour(termination_enabled=False)
    assert off.state_value(q, lambda: q.mean(-1)).tolist() == [3.0, 2.0]
    assert StageBehaviour(fixed_option=2).state_value(q, never_called).tolist() == [3.0, 0.0]


def test_values_are_checked_and_the_object_is_frozen():
    assert StageBehaviour(np.int64(2)).fixed_option == 2
    assert type(StageBehaviour(np.int64(2)).fixed_option) is int
    for bad in (True, -1, 1.5, "1"):
        with pytest.raises(ValueError, match="fixed_option must be None or an int >= 0"):
            StageBehaviour(bad)
    with pytest.raises(ValueError, match="termination_enabled must be a bool"):
        StageBehaviour(termination_enabled=1)
    assert StageBehaviour(1).checked(2) == StageBehaviour(1)
    with pytest.raises(ValueError, match=r"in \[0, 1\], got 2"):
        StageBehaviour(2).checked(2)
    with pytest.raises(dataclasses.FrozenInstanceError):
        StageBehaviour().fixed_option = 1
    assert StageBehaviour(1).forced and not StageBehaviour().forced and FREE == StageBehaviour()


# -- plain data -----------------------------------------------------------------------------


@pytest.mark.parametrize("behaviour", BEHAVIOURS, ids=str)
def test_to_dict_from_dict_round_trip(behaviour):
    data = behaviour.to_dict()
    assert data == {
        "fixed_option": behaviour.fixed_option,
        "termination_enabled": behaviour.termination_enabled,
    }
    assert {type(v) for v in data.values()} <= {int, bool, type(None)}
    assert json.loads(json.dumps(data)) == data  # plain data: no class needed to read it
    assert StageBehaviour.from_dict(data) == behaviour
    assert StageBehaviour.from_dict(json.loads(json.dumps(data))) == behaviour
    assert pickle.loads(pickle.dumps(behaviour)) == behaviour  # (in a pickled policy too)


def test_from_dict_refuses_unknown_fields_and_bad_values():
    with pytest.raises(ValueError, match=r"unknown StageBehaviour fields \['beta'\]"):
        StageBehaviour.from_dict({"fixed_option": None, "beta": 0})
    with pytest.raises(ValueError, match="fixed_option"):
        StageBehaviour.from_dict({"fixed_option": -2})
    assert StageBehaviour.from_dict({}) == FREE


# -- who holds it ---------------------------------------------------------------------------


def _agent(n_options=3):
    return build_option_agent(3, Bounded(-1.0, 1.0, shape=(1,)), n_options, hidden=(8,))


def test_stage_behaviour_of_reads_the_executor_at_each_call():
    agent = _agent()
    assert stage_behaviour_of(None) is FREE
    assert stage_behaviour_of(StageBehaviour(2)) == StageBehaviour(2)
    assert stage_behaviour_of(agent.executor) is FREE
    agent.executor.fixed_option = 2
    assert stage_behaviour_of(agent.executor) == StageBehaviour(fixed_option=2)
    with pytest.raises(TypeError, match="StageBehaviour"):
        stage_behaviour_of(SimpleNamespace(fixed_option=1, termination_enabled=True))


def test_executor_attributes_are_views_of_its_stage_behaviour():
    executor = _agent().executor
    assert executor.stage_behaviour == FREE
    executor.termination_enabled = False
    executor.fixed_option = 2
    assert executor.stage_behaviour == StageBehaviour(2, termination_enabled=False)
    executor.stage_behaviour = StageBehaviour(fixed_option=0)
    assert executor.fixed_option == 0 and executor.termination_enabled is True
    with pytest.raises(ValueError, match=r"fixed_option must be None or an int in \[0, 2\]"):
        executor.stage_behaviour = StageBehaviour(fixed_option=3)
    with pytest.raises(ValueError, match=r"fixed_option must be None or an int in \[0, 2\]"):
        executor.fixed_option = True
    with pytest.raises(TypeError, match="must be a StageBehaviour"):
        executor.stage_behaviour = {"fixed_option": 1}
    assert executor.stage_behaviour == StageBehaviour(fixed_option=0)  # unchanged by the errors


def test_executor_acts_by_its_stage_behaviour():
    torch.manual_seed(0)
    executor = _agent().executor
    td = TensorDict(
        observation=torch.randn(6, 3),
        prev_option=torch.tensor([0, 1, 2, 0, 1, 2]),
        is_init=torch.tensor([[True], [True], [True], [False], [False], [False]]),
        batch_size=[6],
    )
    executor.stage_behaviour = StageBehaviour(fixed_option=1, termination_enabled=False)
    out = executor(td.clone())
    assert out["option"].tolist() == [1] * 6 and (out["option_log_prob"] == 0).all()
    # beta: 0 (disabled) at the episode starts and for w_{t-1} = w*, 1 for a forced switch
    assert out["termination_prob"].tolist() == [0.0, 0.0, 0.0, 1.0, 0.0, 1.0]
    assert out["termination"].tolist() == [False, False, False, True, False, True]


# -- sent to workers as data ----------------------------------------------------------------


class _RecordingCollector:
    """Stands in for TorchRL's multi-worker collector under :class:`WorkerHooks`."""

    def __init__(self, *args, policy, **kwargs):
        self.num_workers, self.calls, self.workers_closed = 2, [], False

    def update_policy_weights_(self, *args, **kwargs):
        pass

    def map_fn(self, name, args):
        self.calls.append((name, args))


class _Hooks(WorkerHooks, _RecordingCollector):
    workers_closed = False


def test_stage_behaviours_are_plain_data_per_executor_path():
    agent = _agent()
    assert stage_behaviours(agent.executor) == {"": FREE.to_dict()}
    scale = TensorDictModule(torch.nn.Identity(), in_keys=["observation"], out_keys=["obs"])
    wrapped = TensorDictSequential(scale, agent.executor)
    agent.executor.fixed_option = 2
    (path,) = stage_behaviours(wrapped)
    assert wrapped.get_submodule(path) is agent.executor
    assert stage_behaviours(wrapped)[path] == {"fixed_option": 2, "termination_enabled": True}
    assert stage_behaviours(scale) == {}  # a flat policy has no stage behaviour


def test_worker_hooks_send_a_changed_stage_behaviour_as_data():
    agent = _agent()
    hooks = _Hooks(policy=agent.executor)
    hooks.update_policy_weights_()
    assert hooks.calls == []  # the workers' copies were built with this behaviour
    agent.executor.fixed_option = 1
    agent.executor.termination_enabled = False
    hooks.update_policy_weights_()
    sent = {"": {"fixed_option": 1, "termination_enabled": False}}
    assert hooks.calls == [("set_stage_behaviours", [(sent,), (sent,)])]
    [(data,), _] = hooks.calls[0][1]
    assert json.loads(json.dumps(data)) == data  # plain data, not the object or attributes
    hooks.update_policy_weights_()
    assert len(hooks.calls) == 1  # unchanged: nothing sent
    agent.executor.stage_behaviour = FREE
    hooks.update_policy_weights_()
    assert hooks.calls[-1] == ("set_stage_behaviours", [({"": FREE.to_dict()},)] * 2)


def test_a_worker_puts_its_executor_in_the_stage_it_receives():
    worker_policy = _agent().executor
    worker = SimpleNamespace(policy=worker_policy)
    WorkerCollector.set_stage_behaviours(
        worker, {"": {"fixed_option": 2, "termination_enabled": False}}
    )
    assert worker_policy.stage_behaviour == StageBehaviour(2, termination_enabled=False)
    with pytest.raises(RuntimeError, match=r"no modules \['missing'\]"):
        WorkerCollector.set_stage_behaviours(worker, {"missing": FREE.to_dict()})
    with pytest.raises(ValueError, match=r"in \[0, 2\]"):  # checked against the worker's agent
        WorkerCollector.set_stage_behaviours(worker, {"": {"fixed_option": 3}})
