"""glibc's heap thresholds in grid workers (truckride.search.workerheap)."""
import json
import subprocess
import sys

import pytest

from truckride.search.workerheap import needs_settling

# Allocates and frees a 1 MiB array 40 times (above glibc's fixed 128 KiB mmap threshold, below
# the 32 MiB it is settled at) and counts the minor page faults, before and after settling.
PROBE = """
import json, os, resource, sys
import numpy as np
from truckride.search.workerheap import settle_heap_thresholds
if len(sys.argv) > 1:
    os.environ["MALLOC_TRIM_THRESHOLD_"] = sys.argv[1]   # set after start: glibc never saw it

def faults():
    np.ones(2**17)                      # a first allocation, so that the count below is steady
    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(40):
        a = np.ones(2**17)              # 1 MiB, every page written
        del a
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0

before = faults()
settled = settle_heap_thresholds()
print(json.dumps({"before": before, "settled": settled, "after": faults(),
                  "again": settle_heap_thresholds()}))
"""


def _probe(env_extra: dict, *args) -> dict:
    import os
    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    env.update(env_extra)
    out = subprocess.run([sys.executable, "-c", PROBE, *args], env=env, capture_output=True, text=True,
                         check=True, timeout=120)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc and /proc are Linux's")
def test_a_worker_started_with_dasks_trim_threshold_stops_faulting_on_large_arrays():
    """dask's nanny starts workers with MALLOC_TRIM_THRESHOLD_=65536: each 1 MiB array is then
    mapped anew, 256 page faults apiece (40 arrays: about 10,000). Settled, the freed block is
    reused: the 40 arrays take the pages of a few at most."""
    res = _probe({"MALLOC_TRIM_THRESHOLD_": "65536"})
    assert res["settled"] and res["again"]
    assert res["before"] >= 40 * 256 * 0.9, res      # every page of every array faulted
    assert res["after"] <= 4 * 256, res


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc and /proc are Linux's")
def test_a_process_glibc_left_dynamic_is_not_touched():
    """Without the variables at start-up (or with one set only later, in os.environ, as the
    nanny does to the process that starts a cluster) glibc's dynamic threshold already reuses
    the block after the first array, and nothing is set."""
    for args in ((), ("65536",)):
        res = _probe({}, *args)
        assert not res["settled"] and not res["again"], (args, res)
        assert res["before"] <= 4 * 256 and res["after"] <= 4 * 256, (args, res)


@pytest.mark.parametrize("environment, expected", [
    ({"MALLOC_TRIM_THRESHOLD_": "65536", "PATH": "/bin"}, True),
    ({"MALLOC_TOP_PAD_": "0"}, True),
    ({"MALLOC_MMAP_MAX_": "65536"}, True),
    ({"MALLOC_TRIM_THRESHOLD_": "65536", "MALLOC_MMAP_THRESHOLD_": "1048576"}, False),  # its owner chose
    ({"PATH": "/bin"}, False),
    (None, False),                                                                    # no /proc
])
def test_needs_settling_only_where_glibc_was_fixed_without_an_mmap_threshold(environment, expected):
    assert needs_settling(environment) is (expected and sys.platform.startswith("linux"))
