"""Ship a trained model: copy a run's model file into lapcam_nodes/models/ with its model card.

    python -m offline.train.ship --run out/train/cnn --name direction_model [--quantize int8] \
        [--compare out/train/qwen ...]

The card (lapcam_nodes/models/direction_model.json) is what the node's default points at
and what tests check the file against: the file name, its sha256, the strategies (ids ->
names), the knowledge-base hash, the dataset path and hash, the code version, the command
that trained it, its test-split metrics, and the runs it was chosen over.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import shutil
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
MODELS = REPO / "lapcam_nodes" / "models"


def _summary(run: Path) -> dict:
    m = json.loads((run / "metrics.json").read_text())
    ev = m["eval"]
    keep = ("n", "acc_u", "acc_v", "acc_z", "f1_u", "f1_v", "f1_z", "acc_mean", "f1_mean", "exact", "acc_strategy")
    return {"run": str(run), "backbone": m["provenance"]["train"]["backbone"], "eval_split": m["eval_split"],
            "best_epoch": m["best_epoch"], **{k: round(ev[k], 4) for k in keep},
            "wall_s_per_epoch": m["wall_s_per_epoch"], "parameters": m["provenance"]["parameters"]}


def ship(run: Path, name: str, quantize: str = "none", compare: list[Path] | None = None,
         out_dir: Path = MODELS, command: str = "", figures: Path | None = REPO / "docs" / "predictor") -> Path:
    """``command``: the command that reproduces the run when it is not the one recorded (a run
    that was stopped and evaluated with --resume: give the equivalent --stop-after command)."""
    m = json.loads((run / "metrics.json").read_text())
    out_dir.mkdir(parents=True, exist_ok=True)
    dst = out_dir / f"{name}.pt"
    shutil.copyfile(run / "model.pt", dst)
    prov = m["provenance"]
    card = {
        "model_file": str(dst.relative_to(REPO)) if dst.is_relative_to(REPO) else str(dst),
        "sha256": hashlib.sha256(dst.read_bytes()).hexdigest(),
        "size_bytes": dst.stat().st_size,
        "backbone": prov["train"]["backbone"],
        "quantize": quantize,
        "strategies": m["strategies"],
        "kb_hash": prov.get("kb_hash", ""),
        "knowledge_base": prov.get("knowledge_base", ""),
        "dataset": prov["dataset"],
        "dataset_hash": prov["dataset_hash"],
        "dataset_code_version": prov.get("dataset_code_version", ""),
        "git_commit": prov["git_commit"],
        "command": command or prov["command"],
        "recorded_command": prov["command"],
        "ship_command": f"python -m offline.train.ship --run {run} --name {name} --quantize {quantize}"
                        + "".join(f" --compare {c}" for c in (compare or [])),
        "metrics": _summary(run),
        "compared_with": [_summary(c) for c in (compare or [])],
    }
    path = out_dir / "direction_model.json"
    path.write_text(json.dumps(card, indent=1))
    if figures is not None:   # the runs' own figures beside the docs, named by backbone
        figures.mkdir(parents=True, exist_ok=True)
        for r in [run] + list(compare or []):
            bb = json.loads((r / "metrics.json").read_text())["provenance"]["train"]["backbone"]
            for f in ("curves.png", "confusion_test.png"):
                if (r / f).is_file():
                    shutil.copyfile(r / f, figures / f"{bb}_{f}")
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", type=Path, required=True)
    ap.add_argument("--name", default="direction_model")
    ap.add_argument("--quantize", default="none", choices=("none", "int8"))
    ap.add_argument("--compare", type=Path, action="append", default=[])
    ap.add_argument("--command", default="", help="the reproducing command, when not the recorded one")
    a = ap.parse_args(argv)
    print(ship(a.run, a.name, a.quantize, a.compare, command=a.command))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
