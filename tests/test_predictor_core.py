"""lapcam_nodes.core.predictor without ROS: both backbones behind one interface, the loss,
the Qwen2-VL patch layout, the model file round trip, int8 quantisation, the frame checks
and every bad-input path of Predictor (it holds and says why, it never raises)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from lapcam_nodes.core.predictor import (DirectionModel, ModelConfig, Predictor, PredictorSettings, build_model,
                                         check_frame, direction_loss, kb_hash, load_model_file, save_model_file)

pytestmark = pytest.mark.timeout(120)
NAMES = ["hold", "track_left", "track_right"]


@pytest.fixture(scope="module", params=["cnn", "qwen"])
def model(request) -> DirectionModel:
    torch.manual_seed(0)
    size = (48, 64) if request.param == "cnn" else (56, 56)
    return build_model(ModelConfig(backbone=request.param, n_strategies=3, image_size=size)).eval()


def test_both_backbones_give_strategy_and_three_axis_logits_at_any_input_size(model):
    for h, w in ((48, 64), (240, 320)):
        x = torch.randint(0, 256, (2, 3, h, w), dtype=torch.uint8)
        s, d = model(x)
        assert s.shape == (2, 3) and d.shape == (2, 3, 3)
        assert torch.isfinite(s).all() and torch.isfinite(d).all()


def test_qwen_text_input_changes_the_output_and_lora_sits_on_q_and_v():
    torch.manual_seed(0)
    m = build_model(ModelConfig(backbone="qwen", n_strategies=3, image_size=(56, 56))).eval()
    x = torch.randint(0, 256, (1, 3, 56, 56), dtype=torch.uint8)
    with torch.no_grad():
        a, b = m(x)[1], m(x, ["left"])[1]
    assert not torch.allclose(a, b), "the voice text must reach the heads"
    lora = [n for n, _ in m.named_modules() if n.endswith("lora_A")]
    assert lora and all(("q_proj" in n or "v_proj" in n) for n in lora)
    cfg = m.encoder.lm.peft_config["default"]
    assert (cfg.r, cfg.lora_alpha, cfg.lora_dropout) == (16, 32, 0.05)


def test_patchify_matches_the_qwen2vl_image_processor_layout():
    from lapcam_nodes.core.predictor.qwen import patchify

    rng = np.random.default_rng(0)
    img = rng.normal(size=(3, 56, 84)).astype(np.float32)
    ours, (gh, gw) = patchify(torch.from_numpy(img)[None], 14, 2, 2)
    # reference: the processor's own numpy code (transformers.models.qwen2_vl, PIL image processor)
    c, H, W = img.shape
    p = img.reshape(c, gh // 2, 2, 14, gw // 2, 2, 14).transpose(1, 4, 2, 5, 0, 3, 6)
    p = np.broadcast_to(p[:, :, :, :, :, None], (*p.shape[:5], 2, *p.shape[5:]))
    ref = p.reshape(gh * gw, c * 2 * 14 * 14)
    assert (gh, gw) == (4, 6)
    np.testing.assert_array_equal(ours.numpy(), ref)


def test_loss_is_direction_plus_weighted_strategy_cross_entropy():
    s = torch.tensor([[2.0, 0.0, 0.0]])
    d = torch.zeros(1, 3, 3)
    d[0, :, 1] = 3.0
    st, dt = torch.tensor([1]), torch.tensor([[1, 1, 0]])
    loss, parts = direction_loss(s, d, st, dt, lambda_s=0.5)
    ce = torch.nn.functional.cross_entropy
    want_dir = (ce(d[:, 0], dt[:, 0]) + ce(d[:, 1], dt[:, 1]) + ce(d[:, 2], dt[:, 2])) / 3
    assert float(loss) == pytest.approx(float(want_dir + 0.5 * ce(s, st)))
    assert parts["l_dir"] == pytest.approx(float(want_dir))


def test_loss_ignores_strategy_labels_of_mirrored_samples():
    s = torch.tensor([[2.0, 0.0, 0.0], [0.0, 1.0, 0.0]], requires_grad=True)
    d = torch.zeros(2, 3, 3, requires_grad=True)
    dt = torch.tensor([[1, 1, 0], [2, 1, 1]])
    ce = torch.nn.functional.cross_entropy
    loss, parts = direction_loss(s, d, torch.tensor([1, -100]), dt, lambda_s=0.5)
    assert parts["l_str"] == pytest.approx(float(ce(s[:1], torch.tensor([1]))))
    loss, parts = direction_loss(s, d, torch.tensor([-100, -100]), dt, lambda_s=0.5)
    assert parts["l_str"] == 0.0 and math.isfinite(parts["loss"])
    loss.backward()            # no strategy label left: still a graph, no NaN in the gradient
    assert torch.isfinite(s.grad).all() and not s.grad.any()


def _frame(value=120):
    rng = np.random.default_rng(1)
    return np.clip(rng.normal(value, 10, (48, 64, 3)), 0, 255).astype(np.uint8)


def test_frame_checks_reject_black_saturated_and_malformed_frames():
    s = PredictorSettings()
    assert check_frame(_frame(), s).ok
    assert "black" in check_frame(np.zeros((48, 64, 3), np.uint8), s).reason
    assert "saturated" in check_frame(np.full((48, 64, 3), 255, np.uint8), s).reason
    assert not check_frame(np.zeros((48, 64), np.uint8), s).ok
    assert "dtype" in check_frame(_frame().astype(np.float32), s).reason
    assert "small" in check_frame(np.full((8, 8, 3), 100, np.uint8), s).reason


@pytest.fixture
def model_file(tmp_path):
    torch.manual_seed(0)
    m = build_model(ModelConfig(backbone="cnn", n_strategies=3, image_size=(48, 64)))
    kb = {"strategies": [{"id": i, "name": n} for i, n in enumerate(NAMES)], "provenance": {"x": 1}}
    (tmp_path / "kb.json").write_text(json.dumps(kb))
    return save_model_file(tmp_path / "m.pt", m.eval(), NAMES, {"kb_hash": kb_hash(kb)}), m


def test_model_file_round_trip_gives_the_same_outputs(model_file):
    path, m = model_file
    loaded, info = load_model_file(path)
    x = torch.from_numpy(_frame()).permute(2, 0, 1)[None]
    with torch.no_grad():
        for a, b in zip(m(x), loaded(x)):
            torch.testing.assert_close(a, b)
    assert info["strategies"] == NAMES


@pytest.mark.parametrize("backbone", ["cnn", "qwen"])
def test_int8_quantisation_keeps_the_predictions_close(tmp_path, backbone):
    torch.manual_seed(0)
    m = build_model(ModelConfig(backbone=backbone, n_strategies=3, image_size=(48, 64) if backbone == "cnn" else (56, 56)))
    path = save_model_file(tmp_path / "m.pt", m.eval(), NAMES)
    fp, _ = load_model_file(path)
    q, _ = load_model_file(path, quantize="int8")     # qwen: LoRA folded into q/v first
    assert any("quantized" in type(mod).__module__ for mod in q.modules())
    x = torch.randint(0, 256, (8, 3, 56, 64), dtype=torch.uint8)
    with torch.no_grad():
        pa, pb = torch.softmax(fp(x)[1], -1), torch.softmax(q(x)[1], -1)
    assert (pa - pb).abs().max() < 0.1


def test_predictor_predicts_and_matches_its_knowledge_base(model_file, tmp_path):
    path, _ = model_file
    p = Predictor(PredictorSettings(model_path=str(path), knowledge_base=str(tmp_path / "kb.json")))
    assert p.error == ""
    out = p.predict(_frame())
    assert out.ok and out.direction in {(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)}
    assert out.strategy_name in NAMES and out.latency_ms > 0
    assert sum(out.prob_u) == pytest.approx(1.0, abs=1e-5)


@pytest.mark.parametrize("case", ["missing", "garbage", "kb_names", "kb_hash"])
def test_predictor_holds_with_the_reason_when_the_model_cannot_be_used(model_file, tmp_path, case):
    path, _ = model_file
    kb = ""
    if case == "missing":
        path = tmp_path / "nope.pt"
    elif case == "garbage":
        path = tmp_path / "bad.pt"
        path.write_bytes(b"not a model")
    elif case == "kb_names":
        kb = tmp_path / "other.json"
        kb.write_text(json.dumps({"strategies": [{"id": 0, "name": "x"}]}))
    else:
        kb = tmp_path / "other.json"
        kb.write_text(json.dumps({"strategies": [{"id": i, "name": n} for i, n in enumerate(NAMES)], "extra": 1}))
    p = Predictor(PredictorSettings(model_path=str(path), knowledge_base=str(kb)))
    out = p.predict(_frame())
    assert not out.ok and out.direction == (0, 0, 0) and out.strategy_id == 255
    assert max(out.prob_u) < 0.34, "a hold carries no confidence"
    assert out.reason.startswith("model not loaded"), out.reason
    want = {"missing": "not found", "garbage": "", "kb_names": "do not match", "kb_hash": "trained on knowledge base"}
    assert want[case] in out.reason


def test_predictor_holds_on_bad_frames_without_raising(model_file):
    path, _ = model_file
    p = Predictor(PredictorSettings(model_path=str(path)))
    for bad in (np.zeros((48, 64, 3), np.uint8), np.full((48, 64, 3), 255, np.uint8), None, "img",
                np.zeros((48, 64, 4), np.uint8)):
        out = p.predict(bad)
        assert not out.ok and out.direction == (0, 0, 0) and out.reason


def test_config_file_documents_exactly_the_node_parameters_with_their_defaults():
    import yaml

    from lapcam_nodes.core.params import REPO_ROOT
    from lapcam_nodes.direction_predictor import DEFAULTS

    cfg = yaml.safe_load((REPO_ROOT / "config" / "predictor.yaml").read_text())["/**"]["ros__parameters"]
    assert set(cfg) == set(DEFAULTS)
    for k, v in DEFAULTS.items():
        assert cfg[k] == v, k


def test_min_axis_prob_holds_an_unsure_axis(model_file):
    path, _ = model_file
    p = Predictor(PredictorSettings(model_path=str(path), min_axis_prob=0.999))
    out = p.predict(_frame())
    assert out.ok and out.direction == (0, 0, 0)     # an untrained model is never that sure


def test_shipped_model_loads_matches_its_card_and_meets_the_latency_budget():
    from lapcam_nodes.core.params import REPO_ROOT

    import hashlib

    card = REPO_ROOT / "lapcam_nodes" / "models" / "direction_model.json"
    c = json.loads(card.read_text())
    path = REPO_ROOT / c["model_file"]
    assert hashlib.sha256(path.read_bytes()).hexdigest() == c["sha256"], "the card describes another file"
    assert path.stat().st_size < 8 * 2 ** 20, "small enough to commit"
    assert c["dataset_hash"] and c["kb_hash"] and c["git_commit"] and "offline.train" in c["command"]
    p = Predictor(PredictorSettings(model_path=c["model_file"], quantize=c.get("quantize", "none")), root=REPO_ROOT)
    assert p.error == ""
    assert p.strategies == c["strategies"]
    assert p.info["meta"]["kb_hash"] == c["kb_hash"]
    from lapcam_nodes.direction_predictor import DEFAULTS

    assert DEFAULTS["model_path"] == c["model_file"], "the node's default is the shipped model"
    frame = np.clip(np.random.default_rng(0).normal(120, 20, (240, 320, 3)), 0, 255).astype(np.uint8)
    lat = sorted(p.predict(frame).latency_ms for _ in range(30))
    assert lat[len(lat) // 2] < 50.0     # the 10 Hz budget (p99 measured in the node: benchmarks/predictor.txt)
