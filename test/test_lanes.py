"""The parallel lane pool computes exactly what the serial kernel computes."""

import threading

import numpy as np
import pytest

from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model import lanes
from ground_height_corrector.model.params import load_config
from ground_height_corrector.model.scenario import Scenario


@pytest.fixture(scope='module')
def scenario():
    return Scenario(load_config())


def _integrate(scenario, offsets, runner):
    n = offsets.size
    state = np.repeat(scenario.prefix_state[:, None], n, axis=1)
    acc = np.repeat(scenario.prefix_acc[:, None], n, axis=1)
    args = (scenario.pattern.table, scenario.ground, scenario.changed, scenario.arm,
            scenario.split, scenario.n_steps, scenario.dt, scenario.prm, state, acc,
            np.ascontiguousarray(offsets, dtype=np.float64))
    runner(args)
    return state, acc


@pytest.mark.parametrize('n_lanes', [1, dyn.CHUNK - 1, dyn.CHUNK, dyn.CHUNK + 1, 161])
@pytest.mark.parametrize('n_threads', [1, 2, 3])
def test_pool_is_bit_for_bit_the_serial_kernel(scenario, n_lanes, n_threads):
    offsets = np.linspace(-0.06, 0.06, n_lanes)
    want = _integrate(scenario, offsets, lambda a: dyn.simulate_lanes_serial(*a))
    lanes.pool().prepare(n_threads)
    got = _integrate(scenario, offsets, lambda a: lanes.pool().run(a, n_threads))
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])
    assert np.isfinite(got[0]).all()


def test_concurrent_callers_each_get_their_own_lanes(scenario):
    grids = [np.linspace(-0.05 + 0.002 * i, 0.03, 40 + 7 * i) for i in range(4)]
    want = [_integrate(scenario, g, lambda a: dyn.simulate_lanes_serial(*a))[1] for g in grids]
    got = [None] * len(grids)

    def call(i):
        for _ in range(3):
            got[i] = _integrate(scenario, grids[i], lambda a: lanes.pool().run(a, 2))[1]

    threads = [threading.Thread(target=call, args=(i,)) for i in range(len(grids))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
        assert not t.is_alive()
    for w, g in zip(want, got):
        np.testing.assert_array_equal(g, w)


@pytest.mark.parametrize('n_lanes', [1, 16, 17, 161, 321])
def test_chunk_order_is_a_permutation_from_the_middle_out(n_lanes):
    order = lanes.chunk_order(n_lanes)
    n_chunks = -(-n_lanes // dyn.CHUNK)
    assert sorted(order.tolist()) == list(range(n_chunks))
    assert order[0] in (n_chunks // 2, (n_chunks - 1) // 2)
    assert set(order[-2:].tolist()) <= {0, n_chunks - 1}


def test_reference_lane_in_the_batch_equals_a_separate_reference_run():
    config = load_config()
    offsets = np.linspace(-0.04, 0.03, 33)
    inline = Scenario(config)
    k_inline, raw_inline = inline.cost(offsets)
    separate = Scenario(config)
    reference = separate.reference
    k_separate, raw_separate = separate.cost(offsets)
    for name in reference:
        np.testing.assert_array_equal(inline.reference[name], reference[name])
        np.testing.assert_array_equal(raw_inline[name], raw_separate[name])
    np.testing.assert_array_equal(k_inline, k_separate)
    assert raw_inline['abs_phi_max'].shape == offsets.shape


def test_one_wake_up_per_batch_however_often_it_is_prepared(scenario):
    pool = lanes.LanePool()
    pool.prepare(2)
    pool.prepare(2)                    # the solver after the node: the helper spins already
    assert pool._wake == 1
    offsets = np.linspace(-0.02, 0.02, 40)
    want = _integrate(scenario, offsets, lambda a: dyn.simulate_lanes_serial(*a))
    got = _integrate(scenario, offsets, lambda a: pool.run(a, 2))
    np.testing.assert_array_equal(got[1], want[1])
    pool.prepare(2)                    # the next batch gets its own
    assert pool._wake == 2


def test_released_helpers_stop_spinning_and_the_next_batch_still_gets_them(scenario):
    """release() after prepare(): the helper sleeps again (no CPU); prepare + batch work on."""
    import time
    pool = lanes.LanePool()
    pool.prepare(2)
    time.sleep(0.002)                  # the helper is spinning for the batch now
    pool.release()
    time.sleep(0.005)
    helper = pool._threads[0]
    before = time.clock_gettime(time.pthread_getcpuclockid(helper.ident))
    time.sleep(0.03)                   # longer than a prepared helper would spin
    spent = time.clock_gettime(time.pthread_getcpuclockid(helper.ident)) - before
    assert spent < 0.005
    pool.prepare(2)
    assert pool._posted[0] == pool._serial       # the release is undone
    offsets = np.linspace(-0.02, 0.02, 40)
    want = _integrate(scenario, offsets, lambda a: dyn.simulate_lanes_serial(*a))
    got = _integrate(scenario, offsets, lambda a: pool.run(a, 2))
    np.testing.assert_array_equal(got[1], want[1])


def test_block_chunks_cut_each_block_without_mixing_tables():
    from ground_height_corrector.model import dynamics as dyn
    from ground_height_corrector.model.lanes import block_chunks
    table, lo, hi = block_chunks([2, 0], [dyn.CHUNK + 3, 2])
    assert table.tolist() == [2, 2, 0]
    assert lo.tolist() == [0, dyn.CHUNK, dyn.CHUNK + 3]
    assert hi.tolist() == [dyn.CHUNK, dyn.CHUNK + 3, dyn.CHUNK + 5]


def test_padded_width_rounds_a_remainder_up_to_a_whole_vector_within_a_chunk():
    for lanes_ in range(1, dyn.CHUNK + 1):
        width = dyn.padded_width(lanes_)
        assert lanes_ <= width <= dyn.CHUNK
        rest = lanes_ % dyn.VECTOR_LANES
        if rest < dyn.PAD_FROM:
            assert width == lanes_            # a lone scalar lane is cheaper than a vector
        else:
            assert width % dyn.VECTOR_LANES == 0 and width - lanes_ < dyn.VECTOR_LANES


@pytest.mark.parametrize('n_lanes', range(1, 2 * dyn.CHUNK + 2))
def test_every_chunk_width_gives_each_lane_what_it_gets_alone(scenario, n_lanes):
    # Padding lanes are copies of a chunk's last one: they must not leak into any lane
    # (of this chunk or the next), and the chunk must stop at the same sample (lanes
    # that fall early and late mixed).
    offsets = np.linspace(-0.05, 0.04, n_lanes)
    got = _integrate(scenario, offsets, lambda a: dyn.simulate_lanes_serial(*a))
    for j, offset in enumerate(offsets):
        alone = _integrate(scenario, np.array([offset]), lambda a: dyn.simulate_lanes_serial(*a))
        np.testing.assert_array_equal(got[0][:, j], alone[0][:, 0])
        np.testing.assert_array_equal(got[1][:, j], alone[1][:, 0])
    if n_lanes > 2:                    # the grid reaches both fall cliffs
        assert 0 < np.count_nonzero(got[1][dyn.A_FELL]) < n_lanes
