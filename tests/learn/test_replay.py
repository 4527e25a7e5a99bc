"""The replay buffer: FIFO ring, uniform sampling with an explicit Generator, checkpoint round trip."""

from __future__ import annotations

import numpy as np
import pytest

from fieldste.learn.replay import Batch, ReplayBuffer


def _fill(buf: ReplayBuffer, start: int, n: int) -> None:
    i = np.arange(start, start + n, dtype=np.float32)
    buf.add(np.repeat(i[:, None], 3, 1), np.repeat(i[:, None], 2, 1), i, np.repeat(i[:, None] + 0.5, 3, 1),
            i % 2 == 0)


def test_buffer_keeps_the_newest_transitions_when_full():
    buf = ReplayBuffer(5, 3, 2)
    _fill(buf, 0, 4)
    _fill(buf, 4, 3)
    assert len(buf) == 5 and buf.added == 7
    assert sorted(buf.reward.tolist()) == [2, 3, 4, 5, 6]


def test_sample_is_a_namedtuple_of_aligned_rows():
    buf = ReplayBuffer(100, 3, 2)
    _fill(buf, 0, 50)
    b = buf.sample(256, np.random.default_rng(0))
    assert isinstance(b, Batch) and b.obs.shape == (256, 3) and b.action.shape == (256, 2)
    assert np.array_equal(b.obs[:, 0], b.reward) and np.array_equal(b.next_obs[:, 0], b.reward + 0.5)
    assert np.array_equal(b.terminated, (b.reward % 2 == 0).astype(np.float32))


def test_sampling_is_seeded():
    buf = ReplayBuffer(100, 3, 2)
    _fill(buf, 0, 100)
    a = buf.sample(10, np.random.default_rng(3)).reward
    b = buf.sample(10, np.random.default_rng(3)).reward
    assert np.array_equal(a, b)


def test_state_dict_round_trip_restores_contents_and_position():
    buf = ReplayBuffer(8, 3, 2)
    _fill(buf, 0, 11)
    other = ReplayBuffer(8, 3, 2)
    other.load_state_dict(buf.state_dict())
    assert (other.ptr, other.size, other.added) == (buf.ptr, buf.size, buf.added)
    assert np.array_equal(other.reward, buf.reward) and np.array_equal(other.obs, buf.obs)
    with pytest.raises(ValueError, match="shape mismatch"):
        ReplayBuffer(8, 4, 2).load_state_dict(buf.state_dict())


def test_empty_buffer_refuses_to_sample():
    with pytest.raises(ValueError, match="empty"):
        ReplayBuffer(4, 3, 2).sample(1, np.random.default_rng(0))


def test_a_sample_is_the_rows_of_its_indices():
    """``sample`` = ``take(indices(...))`` with the same draw: the trainer draws the indices in its thread and the
    learner's side thread gathers them."""
    import numpy as np

    from fieldste.learn.replay import ReplayBuffer
    buf = ReplayBuffer(50, 3, 2)
    rng = np.random.default_rng(0)
    buf.add(rng.random((40, 3)), rng.random((40, 2)), rng.random(40), rng.random((40, 3)), rng.random(40) < 0.5)
    a = buf.sample(16, np.random.default_rng(7))
    idx = buf.indices(16, np.random.default_rng(7))
    assert idx.max() < 40
    b = buf.take(idx)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(b.obs, buf.obs[idx])
