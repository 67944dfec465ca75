import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from lonplan.config import TrainConfig
from lonplan.models.inference import load_model
from lonplan.training.trainer import train

SMALL = TrainConfig(
    learning_rate=1e-3,
    decay_rate=0.9,
    decay_steps=4,
    steps=8,
    batch_size=8,
    val_every=4,
    checkpoint_every=2,
    log_every=1,
)
REPO = Path(__file__).resolve().parents[2]


def _weights(run: Path) -> dict[str, torch.Tensor]:
    return load_model(run / "model.pt").net.state_dict()


def test_training_writes_log_curves_checkpoint_and_model(tiny_samples, tmp_path):
    result = train(tiny_samples, tmp_path / "run", steps=4, train_config=SMALL, progress=False)
    rows = list(csv.DictReader((tmp_path / "run" / "log.csv").open()))
    assert [int(r["step"]) for r in rows] == [1, 2, 3, 4]
    assert rows[-1]["val_loss"] and len(rows[-1]["val_loss_by_horizon"].split()) == 3
    assert (tmp_path / "run" / "curves.png").stat().st_size > 1000
    assert (tmp_path / "run" / "checkpoints" / "latest.pt").exists()
    model = load_model(tmp_path / "run" / "model.pt")
    assert model.card["steps"] == 4 and result.steps == 4
    assert 0 < result.final_val_loss < 1.0


def test_a_killed_run_resumes_exactly_where_it_stopped(tiny_samples, tmp_path):
    straight = tmp_path / "straight"
    train(tiny_samples, straight, train_config=SMALL, progress=False)

    killed = tmp_path / "killed"
    code = (
        "import sys; from tests.training.test_trainer import SMALL; "
        "from lonplan.training.trainer import train; "
        f"train({str(tiny_samples)!r}, {str(killed)!r}, train_config=SMALL, progress=False)"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=REPO, env=env)
    log = killed / "log.csv"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if log.exists() and sum(1 for _ in log.open()) - 1 >= 5:  # past the step-4 checkpoint
            break
        time.sleep(0.05)
    if proc.poll() is not None:
        pytest.skip("the run finished before it could be killed")
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (killed / "model.pt").exists()

    train(tiny_samples, killed, train_config=SMALL, resume=True, progress=False)
    steps = [int(r["step"]) for r in csv.DictReader(log.open())]
    assert steps == list(range(1, 9))  # rows past the last checkpoint were replaced
    a, b = _weights(straight), _weights(killed)
    for name in a:
        assert torch.allclose(a[name], b[name], atol=1e-6), name


def test_an_existing_run_needs_resume(tiny_samples, tmp_path):
    train(tiny_samples, tmp_path / "r", steps=2, train_config=SMALL, progress=False)
    with pytest.raises(Exception, match="already holds a run"):
        train(tiny_samples, tmp_path / "r", steps=2, train_config=SMALL, progress=False)


@pytest.mark.slow
def test_two_process_ddp_with_gloo(tiny_samples, tmp_path):
    code = (
        "from tests.training.test_trainer import SMALL\n"
        "from lonplan.training.trainer import train\n"
        f"train({str(tiny_samples)!r}, {str(tmp_path / 'ddp')!r}, steps=3, "
        "train_config=SMALL, progress=False)"
    )
    script = tmp_path / "ddp_main.py"
    script.write_text(code + "\n")
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    subprocess.run(
        [
            sys.executable,
            "-m",
            "torch.distributed.run",
            "--nproc-per-node",
            "2",
            "--standalone",
            str(script),
        ],
        cwd=REPO,
        env=env,
        check=True,
        timeout=300,
    )
    rows = list(csv.DictReader((tmp_path / "ddp" / "log.csv").open()))
    assert [int(r["step"]) for r in rows] == [1, 2, 3]
    assert load_model(tmp_path / "ddp" / "model.pt").card["steps"] == 3
