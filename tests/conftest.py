"""Test options: ``--runslow`` enables the long validation runs (``make validate``)."""
import pytest
from mpi4py import MPI


def pytest_addoption(parser):
    parser.addoption("--runslow", action="store_true", help="run the slow validation tests")


def pytest_collection_modifyitems(config, items):
    skip_slow = pytest.mark.skip(reason="slow validation: run with `make validate`")
    skip_serial = pytest.mark.skip(reason="serial-only test skipped under MPI")
    for item in items:
        if "slow" in item.keywords and not config.getoption("--runslow"):
            item.add_marker(skip_slow)
        if "serial" in item.keywords and MPI.COMM_WORLD.size > 1:
            item.add_marker(skip_serial)


@pytest.fixture
def comm():
    return MPI.COMM_WORLD


@pytest.fixture
def shared_tmp_path(tmp_path_factory):
    """A temporary folder that every MPI rank sees (made by rank 0)."""
    path = tmp_path_factory.mktemp("shared") if MPI.COMM_WORLD.rank == 0 else None
    return MPI.COMM_WORLD.bcast(path, root=0)


def pytest_runtest_logreport(report):
    """Under MPI print a failure at once, with its rank.

    A test that fails on one rank only can leave the other rank waiting in a
    collective; pytest's summary then never comes, so the failure is printed here.
    """
    comm = MPI.COMM_WORLD
    if comm.size > 1 and report.failed:
        import sys
        print(f"\n[rank {comm.rank}] FAILED {report.nodeid} ({report.when})\n{report.longreprtext}",
              file=sys.stderr, flush=True)
