"""Is the MetaDrive learner underfit? Refit a finished run's aggregated data offline, then test.

Reads one run of ``torchrl-upms train metadrive`` (its checkpoint folder
``OUT/checkpoints/<rule>-seed<seed>/``: the aggregated dataset and ``config.json``'s learner
recipe), trains a fresh learner of the same recipe on every aggregated row for each
``--epochs`` value (Adam at ``--lr``, or SGD as HACO fits its HG-DAgger: ``--optimizer sgd``;
minibatches of ``--batch-size``, the library's ``train_epochs``), and drives the protocol's
unseen test maps with it alone. Beside each refit it prints the run's own learner's test
numbers (``OUT/test_maps.json``): the table's runs trained 5 epochs per episode on the growing
dataset, so a refit that scores much higher says the learner, not the data, limits the test
success. Needs the ``metadrive`` extra.

    python benchmarks/metadrive_refit.py runs/metadrive/checkpoints/upms-ne-seed0 --epochs 50
    python benchmarks/metadrive_refit.py RUN --epochs 5 20 50 --test-maps 10 --out refit.json
    python benchmarks/metadrive_refit.py RUN --optimizer sgd --lr 5e-4 --batch-size 256 \\
        --epochs 1000                                   # HACO's HG-DAgger fit
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from torchrl_upms import keys
from torchrl_upms.cli.flag_types import NON_NEGATIVE_INT, POSITIVE_FLOAT, POSITIVE_INT, Number
from torchrl_upms.data.learner_io import LEARNER_FACTORIES
from torchrl_upms.data.recipes import build
from torchrl_upms.envs.metadrive import SPLITS
from torchrl_upms.envs.metadrive_eval import evaluate_on_maps, summarize
from torchrl_upms.trainers.aggregation import AggregatedDataset
from torchrl_upms.trainers.losses import ImitationLoss
from torchrl_upms.trainers.run_files import read_run_config
from torchrl_upms.trainers.trainer import train_epochs

SHOWN = ("success_rate", "episodic_cost", "route_completion", "crash_vehicle", "out_of_road")


def dataset_path(run_dir: Path) -> Path:
    """Where the run's last checkpoint keeps its aggregated dataset (checked to be there)."""
    path = run_dir / "checkpoint" / "dataset"
    if not (path / "meta.pt").is_file():
        raise FileNotFoundError(f"No aggregated dataset in {run_dir} (expected {path}/meta.pt).")
    return path


def load_dataset(run_dir: Path) -> AggregatedDataset:
    """The run's aggregated rows, with the shuffling state the run saved."""
    path = dataset_path(run_dir)
    meta = torch.load(path / "meta.pt", weights_only=False)
    dataset = AggregatedDataset([keys.OBSERVATION], max_size=meta["max_size"])
    dataset.load(path)
    return dataset


def as_trained(run_dir: Path, name: str) -> dict | None:
    """Rule ``name``'s own test numbers (``OUT/test_maps.json`` beside ``OUT/checkpoints``)."""
    result = run_dir.parent.parent / "test_maps.json"
    if not result.is_file():
        return None
    totals = json.loads(result.read_text())["runs"].get(name, {})
    return {k: totals.get(f"test_{k}") for k in SHOWN}


def make_optimizer(learner: torch.nn.Module, args: argparse.Namespace) -> torch.optim.Optimizer:
    """Adam at ``--lr``, or SGD at ``--lr`` with ``--weight-decay`` per member as HACO fits its
    HG-DAgger ensemble (one SGD per net, ``haco/algo/HG_Dagger/utils.py`` lines 66-92 at
    16aa2b3). The library's loss averages the K members' losses, so a member's gradient is 1/K
    of its own loss's: SGD runs at K x ``--lr`` with ``--weight-decay`` / K, the same step."""
    if args.optimizer == "adam":
        return torch.optim.Adam(learner.parameters(), lr=args.lr)
    k = getattr(learner, "num_members", 1)
    return torch.optim.SGD(learner.parameters(), lr=args.lr * k, weight_decay=args.weight_decay / k)


def refit(run_dir: Path, spec: dict, epochs: int, args: argparse.Namespace) -> dict:
    """A fresh learner of recipe ``spec`` trained ``epochs`` passes, then tested."""
    dataset = load_dataset(run_dir)  # each refit from the saved shuffling state: order-free
    torch.manual_seed(args.seed)
    learner = build(spec, LEARNER_FACTORIES)
    optimizer = make_optimizer(learner, args)
    started = time.time()
    loss = train_epochs(
        dataset, ImitationLoss(learner), optimizer, epochs=epochs, batch_size=args.batch_size
    )
    fit_s = time.time() - started
    rows = evaluate_on_maps(learner.eval(), num_maps=args.test_maps, workers=args.eval_workers)
    score = summarize(rows)
    fit = dict(optimizer=args.optimizer, lr=args.lr, batch_size=args.batch_size)
    return dict(epochs=epochs, rows=len(dataset), loss=loss, fit_s=fit_s, **fit, **score)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("run", type=Path, help="a run's checkpoint folder")
    parser.add_argument(
        "--epochs", type=POSITIVE_INT, nargs="+", default=[50], help="passes per refit"
    )
    parser.add_argument(
        "--optimizer", choices=("adam", "sgd"), default="adam", help="adam, or sgd (HACO's)"
    )
    parser.add_argument("--lr", type=POSITIVE_FLOAT, default=1e-3, help="the learning rate")
    parser.add_argument(
        "--weight-decay", type=Number(float, low=0), default=1e-5, help="SGD's L2 (HACO's 1e-5)"
    )
    parser.add_argument("--batch-size", type=POSITIVE_INT, default=64, help="minibatch size")
    parser.add_argument("--seed", type=NON_NEGATIVE_INT, default=0, help="the learner's seed")
    test_maps = Number(int, low=1, high=SPLITS["test"][1])
    parser.add_argument("--test-maps", type=test_maps, default=50, help="unseen test maps")
    parser.add_argument("--eval-workers", type=POSITIVE_INT, default=2, help="test processes")
    parser.add_argument("--out", type=Path, help="also write the rows here (JSON)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    dataset_path(args.run)  # a folder without one: the error names it, before any test
    config = read_run_config(args.run)
    rows = []
    own = as_trained(args.run, config["algorithm"]["name"])
    if own is not None:
        print("as trained: " + ", ".join(f"{k} {v:.3f}" for k, v in own.items() if v is not None))
    for epochs in args.epochs:
        row = refit(args.run, config["learner"], epochs, args)
        rows.append(row)
        shown = ", ".join(f"{k} {row[k]:.3f}" for k in SHOWN)
        print(f"refit {epochs} epochs on {row['rows']} rows (loss {row['loss']:.4f}): {shown}")
    if args.out:
        args.out.write_text(json.dumps({"as_trained": own, "refits": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
