"""The opt-in compiled training step (``compile: true``): the losses equal eager ones to float32 rounding, a
compiled run resumes bit-exactly, DP (its own update) trains eagerly and says so.

Inductor compiles each tiny network's forward and backward in ~10-60 s on a busy 2-core CPU (its cache in
/tmp makes later runs of this file faster), so one algorithm, IHIQL, runs the real inductor step here, and
GCMBC's losses go through the same dynamo capture with ``aot_eager`` (no C++ codegen). The other algorithms'
captures take 8-100 s each on the busy 2-core CPU, more than the suite can spend on an option that measured
no faster there: ``python benchmarks/train_step.py --compile`` compares steps beside eager ones."""

import pytest
import torch

from baselines import compiled
from baselines import train as training
from baselines.config import TrainConfig

TASK = "pointmaze-medium-navigate-v0"
TINY = {"batch_size": 32, "hidden": 16, "layers": 1, "log_every": 2, "save_every": 3, "final_eval_episodes": 0,
        "eval_every": 0}
# float32 rounding of reordered sums through a few small layers: observed differences are ~1e-7 relative
RTOL, ATOL = 1e-5, 1e-6


@pytest.fixture(autouse=True)
def _fresh_dynamo():
    """Every agent is a new compile; dynamo's per-function recompile limit must not carry across tests."""
    torch._dynamo.reset()
    yield
    torch._dynamo.reset()


def tiny(pm_file, algo, **kw):
    return training.resolve_config(str(pm_file), "2x1", algo, TASK, {**TINY, "steps": 6, **kw})


def losses_both_ways(config, backend):
    """(eager losses, compiled losses) of one agent on one fixed batch, the agent's generator reset between."""
    from mangobench.loading import load_dataset

    agent, sampler = training.build(config, load_dataset(config["dataset"], config["agent_conf"]))
    batch = agent.make_batch(sampler, config["batch_size"])
    rng = agent.rng.get_state()
    eager = agent.losses(batch)
    agent.rng.set_state(rng)
    return eager, torch.compile(agent.losses, backend=backend, dynamic=False)(batch)


def assert_same_losses(eager, comp):
    (loss_e, info_e), (loss_c, info_c) = eager, comp
    torch.testing.assert_close(loss_c, loss_e, rtol=RTOL, atol=ATOL)
    assert info_c.keys() == info_e.keys()
    for k in info_e:
        torch.testing.assert_close(info_c[k], info_e[k], rtol=RTOL, atol=ATOL, msg=k)


def test_inductor_losses_equal_eager_ones(pm_file):
    assert_same_losses(*losses_both_ways(tiny(pm_file, "ihiql"), "inductor"))


def test_captured_gcmbc_losses_equal_eager_ones(pm_file):
    assert_same_losses(*losses_both_ways(tiny(pm_file, "gcmbc"), "aot_eager"))


def test_a_compiled_run_resumes_bit_exactly(pm_file, resumed_equals_uninterrupted):
    from mangobench.loading import load_dataset

    config = tiny(pm_file, "ihiql", compile=True)
    agent, _ = training.build(config, load_dataset(str(pm_file), "2x1"))  # builds; compiles at the first step
    assert "update" in vars(agent), "compile: true must give the agent the compiled step"
    resumed_equals_uninterrupted(config, stop=4)


def test_dp_trains_eagerly_and_says_so(pm_file, capsys):
    from baselines.dp import DP

    dp = DP.__new__(DP)
    assert not compiled.compiles(dp)
    assert not compiled.use_compiled_update(dp, True)
    assert "training eagerly" in capsys.readouterr().out
    assert "update" not in vars(dp)


def test_the_flag_sets_the_setting_and_it_defaults_off(pm_file):
    import argparse

    from mangobench.commands import train as command

    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    assert parser.parse_args(["--compile"]).compile is True
    assert parser.parse_args([]).compile is None  # None: the saved or default value stands
    assert TrainConfig().compile is False
    assert tiny(pm_file, "ihiql", compile=True)["compile"] is True
