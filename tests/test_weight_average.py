"""Averaging the weights of a pipeline and its fine-tune (``justlmd.pipelines.weight_average``)."""

from __future__ import annotations

import json

import pytest
import torch
from test_pipeline import _random_motion_features, _tiny_denoiser

from justlmd.lmd_dataset.normalizer import MotionNormalizer
from justlmd.models.diffusion import make_scheduler
from justlmd.pipelines import LMDPipeline
from justlmd.pipelines.weight_average import average_pipelines, main


def _save(path, denoiser, motion_norm, music_norm):
    LMDPipeline(denoiser, make_scheduler("ddim"), motion_norm, music_norm).save_pretrained(str(path))
    return path


@pytest.fixture
def pair(tmp_path):
    motion = MotionNormalizer(151).fit(_random_motion_features())
    music = MotionNormalizer(35).fit(torch.randn(200, 35).numpy())
    torch.manual_seed(0)
    before = _tiny_denoiser()
    after = _tiny_denoiser()
    with torch.no_grad():
        for p in after.parameters():
            p.add_(torch.randn_like(p))  # "fine-tuned": every weight moved
    return _save(tmp_path / "before", before, motion, music), _save(tmp_path / "after", after, motion, music)


def test_the_average_is_the_weighted_mean_of_every_weight(tmp_path, pair):
    before, after = pair
    info = average_pipelines(before, after, tmp_path / "mix", weight=0.25)
    assert info["weight_of_second"] == 0.25
    assert json.loads((tmp_path / "mix" / "weight_average.json").read_text())["second"] == str(after)
    a = LMDPipeline.from_pretrained(str(before)).denoiser.state_dict()
    b = LMDPipeline.from_pretrained(str(after)).denoiser.state_dict()
    m = LMDPipeline.from_pretrained(str(tmp_path / "mix"))
    for k, v in m.denoiser.state_dict().items():
        torch.testing.assert_close(v, 0.75 * a[k] + 0.25 * b[k])
    # weight 0 and 1 give the two models back
    average_pipelines(before, after, tmp_path / "zero", weight=0.0)
    z = LMDPipeline.from_pretrained(str(tmp_path / "zero")).denoiser.state_dict()
    assert all(torch.equal(z[k], a[k]) for k in a)


def test_mismatched_pipelines_and_bad_arguments_are_refused(tmp_path, pair, capsys):
    before, after = pair
    other_norm = MotionNormalizer(151).fit(_random_motion_features() * 2.0)
    music = LMDPipeline.from_pretrained(str(before)).music_normalizer
    stranger = _save(tmp_path / "stranger", _tiny_denoiser(), other_norm, music)
    with pytest.raises(ValueError, match="normalizers differ"):
        average_pipelines(before, stranger, tmp_path / "x")
    with pytest.raises(ValueError, match=r"weight must be in \[0, 1\]"):
        average_pipelines(before, after, tmp_path / "x", weight=1.5)
    with pytest.raises(ValueError, match="not a pipeline folder"):
        average_pipelines(before, tmp_path, tmp_path / "x")
    (tmp_path / "taken").mkdir()
    with pytest.raises(ValueError, match="exists"):
        average_pipelines(before, after, tmp_path / "taken")
    assert not (tmp_path / "x").exists()
    assert main([str(before), str(stranger), "--out", str(tmp_path / "y")]) == 2
    assert "normalizers differ" in capsys.readouterr().err
    assert main([str(before), str(after), "--out", str(tmp_path / "y")]) == 0
    assert (tmp_path / "y" / "model_index.json").is_file()
