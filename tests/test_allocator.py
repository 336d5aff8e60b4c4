"""keep_freed_memory: freed activations stay in the process for reuse, not handed back."""

import subprocess
import sys

import pytest

# A 24 MB tensor, touched, then freed, five times: how much of the process's resident memory
# each free hands back to the kernel (the most of the five, in MB). By default glibc serves
# the block with a fresh mmap and unmaps it on free; tuned, it comes from the heap and stays.
# The tuned process imports the allocator module alone (the package imports lazily).
PROBE = """
import sys, torch
if sys.argv[1] == "tuned":
    from torchrl_upms._utils.allocator import keep_freed_memory
    assert keep_freed_memory()
def resident():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096
released = []
for _ in range(5):
    x = torch.ones(6_000_000)
    held = resident()
    del x
    released.append(held - resident())
print(max(released) // 2**20)
"""


def released_mb(mode: str) -> int:
    out = subprocess.run(
        [sys.executable, "-c", PROBE, mode], capture_output=True, text=True, check=True
    )
    return int(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
class TestKeepFreedMemory:
    @pytest.mark.e2e
    def test_freed_blocks_stay_in_the_process(self):
        # Measured here: 22 MB handed back on every free by default, 0 tuned. (A page-fault
        # count of the same loop depends on what the process imported before: glibc's mmap
        # threshold adapts upward after a large free, so it is not this test's measure.)
        assert released_mb("default") >= 16
        assert released_mb("tuned") <= 1
