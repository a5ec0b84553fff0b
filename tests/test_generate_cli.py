"""``justlmd generate`` (``pipelines/generate_cli.py``): the same dance as the Python API, its
options, early and clear errors, the npz it records, its warnings. Uses the tiny random pipeline
and inputs of ``tests/test_pipeline.py``."""

from __future__ import annotations

import json
import re
import sys

import numpy as np
import pytest
import torch
from test_pipeline import (  # noqa: F401  (fixtures are used by name)
    LRC_LINES,
    _assert_offline,
    denoiser,
    files,
    gen,
    normalizers,
    saved_dir,
    shared_lyrics_encoder,
)

from justlmd.models import make_scheduler
from justlmd.pipelines import LMDPipeline, load_pipeline

torch.set_num_threads(1)


def _cli(monkeypatch, argv: list[str]) -> int:
    from justlmd.cli import main

    monkeypatch.setattr(sys, "argv", ["justlmd", *argv])
    return main(argv)


def test_cli_generate_matches_python_api(monkeypatch, tmp_path, files, saved_dir, capsys):
    _assert_offline()
    out = tmp_path / "dance.npz"
    rc = _cli(
        monkeypatch,
        [
            "generate",
            str(files["song4"]),
            "--lyrics",
            str(files["lrc"]),
            "--out",
            str(out),
            "--model",
            str(saved_dir),
            "--steps",
            "3",
            "--seed",
            "1",
        ],
    )
    assert rc == 0 and out.is_file()
    assert '"frames": 120' in capsys.readouterr().out
    with np.load(out, allow_pickle=False) as data:
        poses, trans, fps = data["smpl_poses"], data["smpl_trans"], float(data["fps"])
    api = load_pipeline(saved_dir)
    api.set_progress_bar_config(disable=True)
    ref = api(str(files["song4"]), str(files["lrc"]), num_inference_steps=3, generator=gen(1))
    assert fps == 30 and poses.shape == (120, 72) and np.isfinite(poses).all()
    np.testing.assert_array_equal(poses, ref.poses[0])
    np.testing.assert_array_equal(trans, ref.trans[0])


def test_cli_options_and_scheduler_keep_the_noise_schedule(
    monkeypatch, tmp_path, files, denoiser, normalizers
):
    """--start/--duration/--guidance/--guidance-start/--lyrics-guidance-start/--scheduler/--no-beat-snap reach the pipeline; a swapped sampler keeps the
    model's noise schedule (here 500 training steps, not make_scheduler's default 1000)."""
    _assert_offline()
    model_dir = tmp_path / "model500"
    LMDPipeline(denoiser, make_scheduler("ddim", num_train_timesteps=500), *normalizers).save_pretrained(
        model_dir
    )
    out = tmp_path / "dance.npz"
    rc = _cli(
        monkeypatch,
        [
            "generate",
            str(files["song4"]),
            "--out",
            str(out),
            "--model",
            str(model_dir),
            "--steps",
            "2",
            "--start",
            "1",
            "--duration",
            "2",
            "--guidance",
            "1.5",
            "--guidance-start",
            "0.5",
            "--lyrics-guidance-start",
            "0",
            "--scheduler",
            "unipc",
            "--seed",
            "7",
            "--no-beat-snap",
        ],
    )
    assert rc == 0
    from justlmd.lmd_dataset.core.motion import read_npz_metadata

    meta = read_npz_metadata(out)
    assert meta["beat_snap"] is False and meta["guidance_interval"] == [0.5, 1.0]
    assert meta["lyrics_guidance_interval"] == [0.0, 1.0]
    with np.load(out, allow_pickle=False) as data:
        poses = data["smpl_poses"]
    api = load_pipeline(model_dir)
    api.set_progress_bar_config(disable=True)
    api.scheduler = make_scheduler("unipc", num_train_timesteps=500)
    ref = api(
        str(files["song4"]),
        None,
        start=1.0,
        duration=2.0,
        num_inference_steps=2,
        guidance_scale=1.5,
        guidance_start=0.5,
        lyrics_guidance_start=0.0,
        generator=gen(7),
        beat_snap=False,
    )
    assert poses.shape == (60, 72)
    np.testing.assert_array_equal(poses, ref.poses[0])


def test_cli_uses_and_records_a_models_own_sampler_defaults(
    monkeypatch, tmp_path, files, denoiser, normalizers, capsys
):
    own = {"guidance_scale": 3.0, "lyrics_guidance_scale": 0.0, "guidance_start": 0.2}
    model_dir = tmp_path / "own"
    LMDPipeline(denoiser, make_scheduler("ddim"), *normalizers, sampler_defaults=own).save_pretrained(
        model_dir
    )
    from justlmd.lmd_dataset.core.motion import read_npz_metadata

    out = tmp_path / "own.npz"
    base = ["generate", str(files["song4"]), "--lyrics", str(files["lrc"]), "--model", str(model_dir)]
    assert _cli(monkeypatch, [*base, "--steps", "4", "--duration", "2", "--out", str(out)]) == 0
    meta = read_npz_metadata(out)
    assert (meta["guidance"], meta["lyrics_guidance"]) == (3.0, 0.0)
    assert meta["guidance_interval"] == [0.2, 1.0] and meta["lyrics_guidance_interval"] == [0.2, 1.0]
    api = load_pipeline(model_dir)
    api.set_progress_bar_config(disable=True)
    ref = api(str(files["song4"]), str(files["lrc"]), duration=2.0, num_inference_steps=4, generator=gen(0))
    with np.load(out, allow_pickle=False) as data:
        np.testing.assert_array_equal(data["smpl_poses"], ref.poses[0])
    # A flag that only the model's own start makes an empty interval: named with the flags.
    capsys.readouterr()
    rc = _cli(monkeypatch, [*base, "--guidance-end", "0.1", "--out", str(tmp_path / "bad.npz")])
    err = capsys.readouterr().err
    assert rc == 2 and re.search(
        r"guidance_start < guidance_end .*got 0\.2 and 0\.1 \(the --guidance-start/", err
    ), err
    assert "Traceback" not in err and not (tmp_path / "bad.npz").exists()


def test_cli_help_and_errors(monkeypatch, tmp_path, files, saved_dir, capsys):
    with pytest.raises(SystemExit) as info:
        _cli(monkeypatch, ["generate", "--help"])
    assert info.value.code == 0
    text = capsys.readouterr().out
    for flag in ("--lyrics", "--out", "--model", "--start", "--duration", "--steps", "--guidance", "--seed"):
        assert flag in text
    rc = _cli(
        monkeypatch,
        ["generate", str(files["song4"]), "--out", str(tmp_path / "dance.json"), "--model", str(saved_dir)],
    )
    err = capsys.readouterr().err
    assert rc == 2 and "--out must end in .npz" in err and "Traceback" not in err
    assert not (tmp_path / "dance.json").exists()
    rc = _cli(
        monkeypatch,
        [
            "generate",
            str(tmp_path / "nope.wav"),
            "--out",
            str(tmp_path / "d.npz"),
            "--model",
            str(saved_dir),
            "--steps",
            "2",
        ],
    )
    err = capsys.readouterr().err
    assert rc == 2 and "nope.wav" in err
    for model in (tmp_path / "no-model", tmp_path):  # missing, and a folder without model_index.json
        rc = _cli(
            monkeypatch,
            [
                "generate",
                str(files["song4"]),
                "--out",
                str(tmp_path / "d.npz"),
                "--model",
                str(model),
                "--steps",
                "2",
            ],
        )
        err = capsys.readouterr().err
        assert rc == 2 and str(model) in err and "model_index.json" in err, err
    assert not (tmp_path / "d.npz").exists()


def test_cli_checks_inputs_before_loading_the_model(monkeypatch, tmp_path, files, saved_dir, capsys):
    import justlmd.pipelines.pipeline_lmd as pl

    def no_model(*a, **k):
        raise AssertionError("the model was loaded before the inputs were checked")

    monkeypatch.setattr(pl, "load_pipeline", no_model)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    bad_lrc = tmp_path / "bad.lrc"
    bad_lrc.write_text("[00:00.50] hello\nno stamp here\n", encoding="utf-8")
    text_wav = tmp_path / "notes.wav"
    text_wav.write_text("these are my notes, not a song\n" * 20, encoding="utf-8")
    song4, ok_out = str(files["song4"]), str(tmp_path / "d.npz")
    cases = [
        ([str(tmp_path / "nope.wav"), "--out", ok_out], r"nope\.wav"),
        ([str(text_wav), "--out", ok_out], r"notes\.wav: cannot decode audio .*audioread: \w"),
        ([song4, "--out", "/proc/x.npz"], r"--out: cannot write /proc/x\.npz"),
        ([song4, "--out", str(blocker / "d.npz")], r"--out: cannot write .*file is a file"),
        ([song4, "--out", str(tmp_path)], r"--out must end in \.npz"),
        ([song4, "--out", ok_out, "--guidance", "nan"], r"--guidance must be a finite number, got nan"),
        ([song4, "--out", ok_out, "--lyrics-guidance", "inf"], r"--lyrics-guidance must be a finite number"),
        ([song4, "--out", ok_out, "--steps", "0"], r"--steps must be >= 1, got 0"),
        (
            [song4, "--out", ok_out, "--guidance-start", "1"],
            r"--guidance-start and --guidance-end must satisfy 0 <= --guidance-start < --guidance-end <= 1",
        ),
        ([song4, "--out", ok_out, "--guidance-end", "nan"], r"--guidance-end must be a finite number"),
        (
            [song4, "--out", ok_out, "--guidance-start", "0.5", "--lyrics-guidance-end", "0.4"],
            r"0 <= --lyrics-guidance-start < --lyrics-guidance-end <= 1 .*got 0\.5 and 0\.4",
        ),
        ([song4, "--out", ok_out, "--start", "-1"], r"--start must be >= 0"),
        (
            [song4, "--out", ok_out, "--start", "10"],
            r"--start 10 s is at or after the end of .*song4\.wav \(4\.00 s\)",
        ),
        ([song4, "--out", ok_out, "--start", "3.5"], r"leave 0\.50 s .*at least 1 s is needed"),
        ([song4, "--out", ok_out, "--duration", "nan"], r"--duration must be a finite number"),
        ([song4, "--out", ok_out, "--lyrics", str(bad_lrc)], r"bad\.lrc, line 2"),
        ([song4, "--out", ok_out, "--lyrics", str(tmp_path / "none.lrc")], r"none\.lrc"),
        ([song4, "--out", ok_out, "--scheduler", "fastest"], r"--scheduler 'fastest': choose one of"),
        ([song4, "--out", ok_out, "--device", "cuda"], r"--device cuda: .*use cpu"),
        ([song4, "--out", ok_out, "--device", "tpu9"], r"--device tpu9: not a device"),
    ]
    for argv, message in cases:
        rc = _cli(monkeypatch, ["generate", *argv, "--model", str(saved_dir)])
        err = capsys.readouterr().err
        assert rc == 2, (argv, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("justlmd generate: error: "), (argv, err)
        assert re.search(message, lines[0]), (argv, message, err)
        assert ".x." not in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.lrc", "file", "notes.wav"]  # nothing written


def test_cli_npz_records_the_excerpt_for_export_and_edits(monkeypatch, tmp_path, files, saved_dir, capsys):
    from justlmd.lmd_dataset.core.motion import Motion, read_npz_metadata

    out = tmp_path / "d.npz"
    argv = ["generate", str(files["song4"]), "--lyrics", str(files["lrc"]), "--out", str(out)]
    rc = _cli(
        monkeypatch, [*argv, "--model", str(saved_dir), "--steps", "2", "--start", "1", "--duration", "2"]
    )
    assert rc == 0, capsys.readouterr().err
    with np.load(out, allow_pickle=False) as data:  # AIST++ keys as before, plus one JSON string
        assert {"smpl_poses", "smpl_trans", "smpl_scaling", "fps"} <= set(data.files)
        assert data["smpl_poses"].shape == (60, 72)
    assert Motion.load(out).num_frames == 60
    meta = read_npz_metadata(out)
    assert (meta["audio_start"], meta["duration"], meta["fps"]) == (1.0, 2.0, 30.0)
    assert [(d["text"], d["start"], d["end"]) for d in meta["lyrics"]] == [
        (ln.text, ln.start, ln.end)
        for ln in LRC_LINES[:2]  # the lines sung in 1-3 s
    ]
    assert meta["seed"] == 0 and meta["steps"] == 2 and meta["lyrics_file"] == str(files["lrc"])
    info = json.loads(capsys.readouterr().out)
    assert info["lyric_lines"] == 2 and info["lyric_lines_outside"] == 1


def test_cli_warnings_are_one_clear_line(monkeypatch, tmp_path, files, saved_dir, capsys):
    late = tmp_path / "late.lrc"
    late.write_text("[00:03.50] only at the end\n", encoding="utf-8")
    argv = ["generate", str(files["song4"]), "--lyrics", str(late), "--out", str(tmp_path / "d.npz")]
    rc = _cli(monkeypatch, [*argv, "--model", str(saved_dir), "--steps", "2", "--duration", "2"])
    err = capsys.readouterr().err
    assert rc == 0
    warned = [ln for ln in err.splitlines() if "warning" in ln]
    assert warned == [
        f"justlmd generate: warning: none of the 1 lyric line of {late} is sung in the excerpt 0.00-2.00 s "
        "(the lyrics are sung from 3.50 to 4.00 s): the dance follows the music only; move the start or "
        "check the lyrics' time stamps"
    ], err
    assert "UserWarning" not in err and "warnings.warn" not in err
