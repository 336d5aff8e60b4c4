import warnings

import pytest
import torch

warnings.filterwarnings("ignore", category=FutureWarning)
warnings.filterwarnings("ignore", category=UserWarning, module="torchrl")


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)
    yield
