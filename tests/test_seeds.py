"""mango_core.seeds: the named streams keep the numbers the datasets and evaluations were made with, and the
streams never meet."""

import numpy as np
import pytest

from mango_core import seeds


def _legacy(seed, stream_id, i):  # the formula the datagens and the evaluator each wrote out before
    return int(np.random.SeedSequence([seed, stream_id, i]).generate_state(1)[0] >> 1)


def test_dataset_and_manipulation_evaluation_seeds_are_the_published_ones():
    for seed in (0, 3):
        for name, stream_id in (("train", 0), ("val", 1), ("eval", 2)):
            assert [seeds.episode_seed(seed, name, i) for i in range(5)] == [_legacy(seed, stream_id, i) for i in range(5)]
    assert seeds.episode_seed(0, "train", 0) == 1484405855  # the first episode of every shipped seed-0 dataset
    assert seeds.eval_seeds(3, 0) == [1570558271, 980773882, 712700084]


def test_evaluation_skips_excluded_seeds_and_keeps_the_rest_in_order():
    first, second, third, fourth = seeds.eval_seeds(4, 0)
    assert seeds.eval_seeds(3, 0, exclude=[second]) == [first, third, fourth]


def test_locomotion_evaluation_has_a_stream_of_its_own():
    loco = {seeds.loco_eval_seed(0, goal, ep) for goal in range(1, 6) for ep in range(200)}
    assert len(loco) == 5 * 200
    others = {seeds.episode_seed(0, name, i) for name in ("train", "val", "eval") for i in range(1000)}
    assert not loco & others
    assert all(0 <= s < 2**31 for s in loco)


def test_a_stream_takes_its_own_index_length_and_only_known_names():
    # SeedSequence pads short entropy with zeros: [s, 2, i] would equal [s, 2, i, 0]
    assert np.array_equal(np.random.SeedSequence([0, 2, 1]).generate_state(2),
                          np.random.SeedSequence([0, 2, 1, 0]).generate_state(2))
    with pytest.raises(ValueError, match="takes 1 index"):
        seeds.stream(0, "eval", 1, 0)
    with pytest.raises(ValueError, match="unknown seed stream 'test'"):
        seeds.stream(0, "test", 1)
