"""offline.train on a tiny synthetic supervision dataset (written with the miner's own
write_dataset): a run learns a direction that is plainly visible, resume continues where
it stopped, the figures and provenance are written, and the torchrun/DDP path runs with two
CPU processes on gloo. No /tmp data, no GPU."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
STRATEGIES = [{"id": 0, "name": "hold", "direction": [0, 0, 0]}, {"id": 1, "name": "track_left", "direction": [-1, 0, 0]},
              {"id": 2, "name": "track_right", "direction": [1, 0, 0]}]
KB = {"format": "lapcam-strategy-kb/1", "n_clusters": 3, "strategies": STRATEGIES, "provenance": {}}


def synthetic_frame(d: tuple[int, int, int], rng: np.random.Generator, h: int = 48, w: int = 64) -> np.ndarray:
    """Tissue-coloured noise with a bright 'tip' where the label says: du = sign(x - cx),
    dv = sign(y - cy), dz = +1 small tip (far) / -1 large tip (near)."""
    img = np.clip(rng.normal(120, 12, (h, w, 3)), 0, 255).astype(np.uint8)
    img[..., 0] = np.clip(img[..., 0].astype(int) + 50, 0, 255)
    cx = w / 2 + d[0] * w * 0.3 + rng.uniform(-3, 3)
    cy = h / 2 + d[1] * h * 0.3 + rng.uniform(-2, 2)
    r = {1: 2.5, 0: 4.5, -1: 7.0}[d[2]]
    yy, xx = np.mgrid[:h, :w]
    img[(xx - cx) ** 2 + (yy - cy) ** 2 <= r * r] = (240, 240, 240)
    return img


def make_tiny_dataset(root: Path, events_per_proc: int = 10, seed: int = 0) -> Path:
    """4 procedures (2 train, 1 val, 1 test) of 1 s events at 10 Hz; strategy follows du."""
    from offline.mining.dataset import write_dataset
    from offline.mining.params import DatasetParams

    rng = np.random.default_rng(seed)
    procs = []
    for p in range(4):
        events, per_frame, t = [], [], 0.0
        for k in range(events_per_proc):
            d = tuple(int(x) for x in rng.integers(-1, 2, 3))
            sid = {0: 0, -1: 1, 1: 2}[d[0]]
            events.append({"event_id": k, "type": "interaction", "t_s": t, "t_e": t + 0.9, "strategy_id": sid,
                           "strategy_name": STRATEGIES[sid]["name"], "d": list(d)})
            per_frame += [d] * 10
            t += 1.0
        procs.append({"name": f"p{p}", "bag": "", "frame_t": np.arange(len(per_frame)) / 10.0, "events": events,
                      "_d": per_frame, "_seed": seed * 10 + p})

    def frames_of(pr, need):
        r = np.random.default_rng(pr["_seed"])
        return np.stack([synthetic_frame(pr["_d"][int(i)], r) for i in need]), pr["frame_t"][need]

    write_dataset(root, procs, KB, DatasetParams(seed=0), frames_of, {"kb_hash": "synthetic", "code_version": "test"},
                  split_fixed={"p0": "train", "p1": "train", "p2": "val", "p3": "test"})
    return root


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    return make_tiny_dataset(tmp_path_factory.mktemp("tiny"))


def _args(ds: Path, out: Path, *extra: str) -> list[str]:
    return ["--dataset", str(ds), "--out", str(out), "--backbone", "cnn", "--image-size", "48x64", "--batch-size", "32",
            "--lr", "3e-3", "--threads", "1", "--no-progress", *extra]


@pytest.mark.timeout(60)
def test_mirror_flips_the_image_and_its_axis_label_and_drops_the_strategy_label():
    import torch

    from offline.train.data import mirror

    x = torch.arange(2 * 3 * 2 * 4, dtype=torch.uint8).reshape(2, 3, 2, 4)
    s, d = torch.tensor([1, 2]), torch.tensor([[0, 2, 1], [2, 0, 0]])
    g = torch.Generator().manual_seed(0)
    xm, sm, dm = mirror(x, s, d, 1.0, g)
    assert torch.equal(xm, x.flip(-1)) and sm.tolist() == [-100, -100]
    assert dm.tolist() == [[2, 2, 1], [0, 0, 0]]                    # du -1 <-> +1; dv, dz kept
    assert torch.equal(x, torch.arange(48, dtype=torch.uint8).reshape(2, 3, 2, 4))   # input untouched
    xv, sv, dv = mirror(x, s, d, 1.0, g, axis=1)
    assert torch.equal(xv, x.flip(-2)) and dv.tolist() == [[0, 0, 1], [2, 2, 0]]   # dv negated
    xn, sn, dn = mirror(x, s, d, 0.0, g)
    assert xn is x and sn is s and dn is d
    flipped = [mirror(x, s, d, 0.5, g)[1][0].item() == -100 for _ in range(400)]
    assert 0.4 < sum(flipped) / 400 < 0.6


@pytest.mark.timeout(240)
def test_mirrored_training_still_learns_the_side_of_the_tip(tiny, tmp_path):
    """Most samples mirrored each way: were their labels not mirrored with them, most of the
    training set would say the opposite side (u, v learned backwards)."""
    from offline.train.cli import parse
    from offline.train.loop import train

    res = train(parse(_args(tiny, tmp_path, "--epochs", "8", "--class-weights", "none",
                            "--mirror", "0.7", "--mirror-v", "0.7")))
    assert res["eval"]["acc_u"] >= 0.8 and res["eval"]["acc_v"] >= 0.7, res["eval"]
    assert res["provenance"]["train"]["mirror"] == 0.7


@pytest.mark.timeout(240)
def test_cnn_learns_a_visible_direction_and_writes_figures_and_provenance(tiny, tmp_path):
    from offline.train.cli import parse
    from offline.train.loop import train

    res = train(parse(_args(tiny, tmp_path, "--epochs", "8", "--class-weights", "none")))
    ev = res["eval"]
    assert ev["n"] > 40
    assert ev["acc_u"] >= 0.8, ev      # the tip's side is plain to see; chance is about 1/3
    assert ev["acc_v"] >= 0.7, ev
    for name in ("model.pt", "last.pt", "metrics.json", "curves.png", "confusion_test.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert len(m["history"]) == 8 and all(h["wall_s"] > 0 for h in m["history"])
    prov = m["provenance"]
    assert prov["kb_hash"] == "synthetic" and len(prov["dataset_hash"]) == 16 and prov["world_size"] == 1
    assert "offline.train" in prov["command"]
    from lapcam_nodes.core.predictor import load_model_file

    model, info = load_model_file(tmp_path / "model.pt")
    assert info["strategies"] == ["hold", "track_left", "track_right"]
    assert info["meta"]["dataset_hash"] == prov["dataset_hash"]


@pytest.mark.timeout(240)
def test_resume_continues_from_the_last_epoch_and_matches_an_uninterrupted_run(tiny, tmp_path):
    from offline.train.cli import parse
    from offline.train.loop import train

    full = train(parse(_args(tiny, tmp_path / "full", "--epochs", "3", "--seed", "3")))
    train(parse(_args(tiny, tmp_path / "cut", "--epochs", "3", "--seed", "3", "--stop-after", "2")))
    resumed = train(parse(_args(tiny, tmp_path / "cut", "--epochs", "3", "--seed", "3", "--resume")))
    assert [h["epoch"] for h in resumed["history"]] == [1, 2, 3]
    # same seed, same data order, same augmentation stream: the resumed run is the uninterrupted one
    assert resumed["history"][-1]["train_loss"] == pytest.approx(full["history"][-1]["train_loss"], rel=1e-4)


@pytest.mark.timeout(240)
def test_qwen_backbone_trains_through_the_same_command(tiny, tmp_path):
    from offline.train.cli import parse
    from offline.train.loop import train

    res = train(parse(["--dataset", str(tiny), "--out", str(tmp_path), "--backbone", "qwen", "--image-size", "56x56",
                       "--epochs", "1", "--batch-size", "16", "--threads", "1", "--no-progress", "--voice-aug", "0.3"]))
    assert res["eval"]["n"] > 0 and 0.0 <= res["eval"]["acc_u"] <= 1.0
    from lapcam_nodes.core.predictor import load_model_file

    model, info = load_model_file(tmp_path / "model.pt")
    assert info["config"]["backbone"] == "qwen" and info["config"]["lora_r"] == 16
    assert any("lora_A" in k for k in model.state_dict())


@pytest.mark.timeout(300)
def test_torchrun_ddp_with_two_cpu_processes_on_gloo(tiny, tmp_path):
    env = dict(os.environ, OMP_NUM_THREADS="1", GLOO_SOCKET_IFNAME="lo")   # gloo on loopback only
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "offline.train", *_args(tiny, tmp_path, "--epochs", "2")]
    r = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=280)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["provenance"]["world_size"] == 2
    h = m["history"][-1]
    n_train = sum(1 for line in (tiny / "index.csv").read_text().splitlines()[1:] if ",train," in line and line.endswith(",1"))
    # each rank saw its own half of the split (DistributedSampler), together the whole of it
    assert h["samples_per_rank"] < n_train and h["samples"] >= n_train - 32
    assert r.stdout.count("epoch 2:") == 1, "only rank 0 reports"
