"""The DEM sub-cycle split across ranks (fdfem.dem.split) against the serial one, in the
dem-box scene shortened to the first contacts between lattice layers (pairs across the
two ranks' index ranges).  Meaningful under ``mpirun -n 2``; serially the split is off
and the comparison is the serial system with itself."""
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from fdfem.scene.schema import load_scene
from fdfem.simulation.dem_only import dem_system_of_scene

SCENE = Path(__file__).parent.parent / "demos" / "dem-box.toml"
# 256 spheres in the bottom layer, 44 above them: the upper ones (indices 256-299, rank 1
# of 2) land on the lower ones (0-43, rank 0): 44 such contacts at 31 ms
SETS = ["bodies.count=300", "time.t_end=0.04", "time.dt=0.001"]
STEPS = 31


def _systems():
    comm = MPI.COMM_WORLD
    scene = load_scene(SCENE, SETS)
    split = dem_system_of_scene(scene, comm, split_min_bodies=0)
    serial = dem_system_of_scene(scene)
    assert (split.comm is not None) == (comm.size > 1)
    for _ in range(STEPS):
        split.advance(1e-3)
        serial.advance(1e-3)
    return comm, split, serial


def test_split_equals_serial_and_ranks_agree():
    comm, split, serial = _systems()
    b, s = split.bodies, serial.bodies
    assert serial.num_contacts > 100                  # layers and floor in contact
    # the same to round-off (summation order of a body's contact loads)
    for name in ("position", "velocity", "angmom", "omega", "quat", "force", "torque"):
        np.testing.assert_allclose(getattr(b, name), getattr(s, name), rtol=0,
                                   atol=1e-12 * np.abs(getattr(s, name)).max(), err_msg=name)
    assert split.kinetic_energy() == pytest.approx(serial.kinetic_energy(), rel=1e-12)
    assert split.num_contacts == serial.num_contacts
    assert split.rebuilds == serial.rebuilds
    if comm.size == 2:      # the ranges were moved to the work (the contacts are low)
        assert split.split.bounds[1] != 150, split.split.bounds
    # every rank holds the same state, bit for bit
    mine = np.concatenate([b.position.ravel(), b.velocity.ravel(), b.angmom.ravel(),
                           b.quat.ravel(), split.cforce.ravel()])
    for other in comm.allgather(mine):
        assert np.array_equal(other, mine)


def test_split_state_is_the_serial_one():
    """state() gathers the contact lists of the ranks into the serial lists; load_state
    into a fresh split system gives the same next steps."""
    comm, split, serial = _systems()
    a, b = split.state(), serial.state()
    m = int(b["npairs"][0])
    assert int(a["npairs"][0]) == m and int(a["npairs"][1]) == int(b["npairs"][1])
    assert np.array_equal(a["pair_i"][:m], b["pair_i"][:m])
    assert np.array_equal(a["pair_j"][:m], b["pair_j"][:m])
    np.testing.assert_allclose(a["hist"][:m], b["hist"][:m], rtol=1e-12, atol=1e-20)
    np.testing.assert_allclose(a["whist"], b["whist"], rtol=1e-12, atol=1e-20)
    fresh = dem_system_of_scene(load_scene(SCENE, SETS), comm, split_min_bodies=0)
    fresh.bodies.load_state(split.bodies.state())
    fresh.load_state(a)
    for _ in range(3):
        fresh.advance(1e-3)
        split.advance(1e-3)
    np.testing.assert_array_equal(fresh.bodies.position, split.bodies.position)
    np.testing.assert_array_equal(fresh.bodies.velocity, split.bodies.velocity)
    assert fresh.num_contacts == split.num_contacts


def test_the_scene_default_threshold_is_the_dem_one():
    """``dem.split_min_bodies`` defaults to fdfem.dem.system.SPLIT_MIN_BODIES."""
    from fdfem.dem.system import SPLIT_MIN_BODIES
    from fdfem.scene.schema import DemConfig
    assert DemConfig().split_min_bodies == SPLIT_MIN_BODIES


@pytest.mark.skipif(MPI.COMM_WORLD.size != 2, reason="two ranks")
def test_balanced_bounds_split_the_work_equally():
    """Rank 0's 50 bodies cost 3 each, rank 1's 1 each: 200 in all, the new boundary at
    the 34th body (33 x 3 = 99 < 100); within 3 % of the mean nothing moves."""
    from fdfem.dem.split import GhostExchange
    x = GhostExchange(MPI.COMM_WORLD, 100)
    assert list(x.bounds) == [0, 50, 100]
    work = np.full(50, 3.0 if x.comm.rank == 0 else 1.0)
    assert list(x.balanced_bounds(work)) == [0, 34, 100]
    assert x.balanced_bounds(np.full(50, 1.0 if x.comm.rank == 0 else 1.02)) is None


@pytest.mark.skipif(MPI.COMM_WORLD.size != 2, reason="two ranks")
def test_moved_ranges_give_the_serial_run(monkeypatch):
    """The ranges moved back and forth (every third sub-cycle, by the balance's own path:
    contacts gathered, each rank keeping those of its new range) change nothing: the
    state is the serial one to the last bit."""
    from fdfem.dem.split import GhostExchange
    ranges = iter([[0, 40, 300], None, None, [0, 260, 300], None, None] * 10)
    monkeypatch.setattr(GhostExchange, "balanced_bounds",
                        lambda self, work: (lambda b: None if b is None else np.array(b))(next(ranges)))
    comm, split, serial = _systems()
    for name in ("position", "velocity", "angmom", "quat"):
        np.testing.assert_array_equal(getattr(split.bodies, name), getattr(serial.bodies, name))
    assert list(split.split.bounds) == [0, 40, 300]       # set at the 31st sub-cycle
    assert split.num_contacts == serial.num_contacts and split.rebuilds == serial.rebuilds
