"""keep_freed_memory: freed activations are reused, not page-faulted in again."""

import subprocess
import sys

import pytest

# 24 MB blocks: above glibc's mmap threshold, also after it has adapted upward (it rises to
# the size of a freed mmapped block, up to 32 MiB: a process that imported torchrl already
# serves 8 MB blocks from its heap). The tuned process imports the allocator module alone
# (the package imports lazily), so both measure torch's allocations and nothing else.
PROBE = """
import resource, sys, torch
if sys.argv[1] == "tuned":
    from torchrl_upms._utils.allocator import keep_freed_memory
    assert keep_freed_memory()
def faults():
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt
x = torch.ones(6_000_000)  # 24 MB
del x
before = faults()
for _ in range(20):
    x = torch.ones(6_000_000)
    del x
print(faults() - before)
"""


def page_faults(mode: str) -> int:
    out = subprocess.run(
        [sys.executable, "-c", PROBE, mode], capture_output=True, text=True, check=True
    )
    return int(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
class TestKeepFreedMemory:
    def test_freed_blocks_are_reused(self):
        default, tuned = page_faults("default"), page_faults("tuned")
        # By default each 24 MB block is a fresh mapping, faulted in page by page (about 46,900
        # faults here); tuned, the heap grows once (about 5,900) and the block is reused.
        assert default > 30_000
        assert tuned < default / 4
