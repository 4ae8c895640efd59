"""Qwen2.5-VL-architecture encoder: image tokens + optional voice text -> pooled hidden state.

Here no weights can be downloaded, so the default is a tiny model of the same
architecture (Qwen2_5_VLModel from a config: windowed ViT with 2x2 patch merger, M-RoPE
language model) trained from scratch. With ``pretrained_path`` (a local folder holding,
for example, Qwen2.5-VL-7B-Instruct) the real weights and tokenizer are loaded and only
LoRA + heads train. Images are patchified exactly as Qwen2VLImageProcessor does (so the
stock vision tower sees the layout it was trained on), without its torchvision dependency.
"""
from __future__ import annotations

import re
from typing import Sequence

import torch
import torch.nn as nn

from .model import CLIP_MEAN, CLIP_STD, ModelConfig, _to_float

#: Closed vocabulary of the voice channel (lapcam_nodes.core.voice_commands) + fillers.
VOICE_WORDS = (
    "closer nearer advance forward forwards zoom in out move go push back backward backwards further farther away "
    "withdraw retreat left leftward leftwards right rightward rightwards up upward upwards higher down downward "
    "downwards lower stop hold freeze halt wait pause stay resume continue auto automatic carry on clean cleaning "
    "wipe a again and bit camera can could here image it just lens little more moving now ok okay please position "
    "pull scope side slightly small step still thank thanks the then tiny to toward towards view you").split()
SPECIAL = ("<pad>", "<unk>", "<bos>", "<vision_start>", "<vision_end>", "<image_pad>", "<video_pad>")


class VoiceTokenizer:
    """Word-level tokenizer over the voice vocabulary, built locally (no downloads)."""

    def __init__(self, words: Sequence[str] = VOICE_WORDS) -> None:
        self.itos = list(SPECIAL) + sorted(set(words))
        self.stoi = {w: i for i, w in enumerate(self.itos)}
        self.pad_id, self.unk_id, self.bos_id = 0, 1, 2
        self.vision_start_id, self.vision_end_id, self.image_id, self.video_id = 3, 4, 5, 6

    def __len__(self) -> int:
        return len(self.itos)

    def encode(self, text: str | None, max_tokens: int) -> list[int]:
        if not text:
            return []
        words = re.sub(r"[^a-z ]", " ", text.lower().replace("'", "")).split()
        return [self.stoi.get(w, self.unk_id) for w in words][:max_tokens]


def patchify(x: torch.Tensor, patch: int, merge: int, temporal: int) -> tuple[torch.Tensor, tuple[int, int]]:
    """B x C x H x W (normalised) -> (B * gh * gw) x (C * temporal * patch^2), Qwen2-VL patch order."""
    b, c, h, w = x.shape
    gh, gw = h // patch, w // patch
    p = x.reshape(b, c, gh // merge, merge, patch, gw // merge, merge, patch)
    p = p.permute(0, 2, 5, 3, 6, 1, 4, 7)                 # b, gh/m, gw/m, m, m, C, ph, pw
    p = p.unsqueeze(6).expand(*p.shape[:6], temporal, patch, patch)
    return p.reshape(b * gh * gw, c * temporal * patch * patch), (gh, gw)


def tiny_config(cfg: ModelConfig, vocab: int, tok: VoiceTokenizer):
    from transformers import Qwen2_5_VLConfig

    head_dim = cfg.qwen_hidden // cfg.qwen_heads
    half = head_dim // 2                                    # M-RoPE sections (t, h, w) sum to head_dim / 2
    sec = [half - 2 * (half // 3), half // 3, half // 3]
    return Qwen2_5_VLConfig(
        text_config=dict(vocab_size=vocab, hidden_size=cfg.qwen_hidden, intermediate_size=2 * cfg.qwen_hidden,
                         num_hidden_layers=cfg.qwen_layers, num_attention_heads=cfg.qwen_heads,
                         num_key_value_heads=cfg.qwen_kv_heads, max_position_embeddings=512,
                         bos_token_id=tok.bos_id, eos_token_id=tok.pad_id, pad_token_id=tok.pad_id,
                         rope_parameters={"rope_type": "default", "mrope_section": sec, "rope_theta": 10000.0}),
        vision_config=dict(depth=cfg.qwen_vision_depth, hidden_size=cfg.qwen_vision_hidden,
                           intermediate_size=2 * cfg.qwen_vision_hidden, num_heads=cfg.qwen_heads,
                           out_hidden_size=cfg.qwen_hidden, patch_size=cfg.qwen_patch, spatial_merge_size=2,
                           temporal_patch_size=2, window_size=4 * cfg.qwen_patch,
                           fullatt_block_indexes=[cfg.qwen_vision_depth - 1]),
        image_token_id=tok.image_id, video_token_id=tok.video_id, vision_start_token_id=tok.vision_start_id,
        vision_end_token_id=tok.vision_end_id)


class QwenEncoder(nn.Module):
    """Qwen2_5_VLModel + LoRA on q/v; h_t = masked mean of the last hidden state."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        import transformers
        from peft import LoraConfig, get_peft_model

        transformers.logging.set_verbosity_error()
        self.cfg = cfg
        if cfg.pretrained_path:
            from transformers import AutoTokenizer, Qwen2_5_VLModel

            base = Qwen2_5_VLModel.from_pretrained(cfg.pretrained_path, local_files_only=True)
            self.hf_tokenizer = AutoTokenizer.from_pretrained(cfg.pretrained_path, local_files_only=True)
            self.tok = VoiceTokenizer()
            c = base.config
            self.tok.image_id, self.tok.vision_start_id, self.tok.vision_end_id = (
                c.image_token_id, c.vision_start_token_id, c.vision_end_token_id)
            self.tok.pad_id = self.hf_tokenizer.pad_token_id or 0
        else:
            from transformers import Qwen2_5_VLModel

            self.hf_tokenizer = None
            self.tok = VoiceTokenizer()
            base = Qwen2_5_VLModel(tiny_config(cfg, len(self.tok), self.tok))
        vc = base.config.vision_config
        self.patch, self.merge, self.temporal = int(vc.patch_size), int(vc.spatial_merge_size), int(vc.temporal_patch_size)
        unit = self.patch * self.merge
        h, w = cfg.image_size
        self.size = (max(unit, h // unit * unit), max(unit, w // unit * unit))
        lora = LoraConfig(r=cfg.lora_r, lora_alpha=cfg.lora_alpha, lora_dropout=cfg.lora_dropout,
                          target_modules=list(cfg.lora_targets))
        self.lm = get_peft_model(base, lora)
        if cfg.train_base and not cfg.pretrained_path:    # from scratch: LoRA alone on random weights learns nothing
            for p in self.lm.parameters():
                p.requires_grad_(True)
        self.dim = int(base.config.text_config.hidden_size)
        self.register_buffer("mean", torch.tensor(CLIP_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(CLIP_STD).view(1, 3, 1, 1), persistent=False)

    def _text_ids(self, text: str | None) -> list[int]:
        if self.hf_tokenizer is not None:
            return self.hf_tokenizer(text or "", add_special_tokens=False)["input_ids"][: self.cfg.text_max_tokens]
        return self.tok.encode(text, self.cfg.text_max_tokens)

    def forward(self, images: torch.Tensor, text: Sequence[str | None] | None = None) -> torch.Tensor:
        x = (_to_float(images, self.size) - self.mean) / self.std
        b = x.shape[0]
        pix, (gh, gw) = patchify(x, self.patch, self.merge, self.temporal)
        n_img = gh * gw // (self.merge ** 2)
        texts = list(text) if text is not None else [None] * b
        rows = [[self.tok.vision_start_id] + [self.tok.image_id] * n_img + [self.tok.vision_end_id]
                + self._text_ids(t) for t in texts]
        n = max(len(r) for r in rows)
        ids = torch.full((b, n), self.tok.pad_id, dtype=torch.long, device=x.device)
        mask = torch.zeros((b, n), dtype=torch.long, device=x.device)
        for i, r in enumerate(rows):      # right padding, masked out of attention and of the pooling
            ids[i, : len(r)] = torch.tensor(r, device=x.device)
            mask[i, : len(r)] = 1
        thw = torch.tensor([[1, gh, gw]] * b, device=x.device)
        out = self.lm(input_ids=ids, attention_mask=mask, pixel_values=pix, image_grid_thw=thw)
        hs = out.last_hidden_state
        m = mask.unsqueeze(-1).to(hs.dtype)
        return (hs * m).sum(1) / m.sum(1).clamp(min=1.0)
