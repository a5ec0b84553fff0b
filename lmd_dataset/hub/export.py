"""Export built JustLMD configs to the script-free Hugging Face Hub layout.

One config (:func:`export_to_hub_layout`), written atomically (into a temporary folder beside
``out_dir``, renamed at the end)::

    <out_dir>/README.md                                 dataset card (YAML front matter + prose)
    <out_dir>/data/<split>-00000-of-0000N.parquet      shards, audio bytes embedded

``datasets.load_dataset(str(out_dir))`` (also ``streaming=True``) then returns the builder's
features and values: the features are stored both in each shard's Arrow schema metadata and in
the card's ``dataset_info``. All configs in one folder (:func:`export_configs_to_hub_layout`,
what ``justlmd prepare --config all`` writes and ``--push-to-hub`` uploads)::

    <out_dir>/README.md                                 card: YAML ``configs:`` with data_files per
                                                        config and split, ``dataset_info`` per config
    <out_dir>/<config>/<split>-00000-of-0000N.parquet  songs/, clips/, sliced/

``datasets.load_dataset(str(out_dir), "clips")`` loads one config (the repo id works the same
once the folder is pushed). Audio referenced by path (the ``songs`` config) is read and
embedded with ``datasets.table.embed_table_storage``, as ``push_to_hub`` does; its ``path``
becomes the file's base name.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import datasets
import pyarrow as pa
import pyarrow.parquet as pq
import yaml

from ..core.io_utils import atomic_dir

__all__ = [
    "CITATION",
    "FIELD_DOCS",
    "AudioStatus",
    "ConfigCard",
    "audio_status",
    "configs_card",
    "dataset_card",
    "export_configs_to_hub_layout",
    "export_to_hub_layout",
]

CITATION = """@misc{yin2023justlmd,
  title         = {Music- and Lyrics-driven Dance Synthesis},
  author        = {Yin, Wenjie and Yao, Qingyuan and Yu, Yi and Yin, Hang and Kragic, Danica and Bj{\\"o}rkman, M{\\aa}rten},
  year          = {2023},
  eprint        = {2310.00455},
  archivePrefix = {arXiv}
}"""

SPLIT_ORDER = ("train", "validation", "test")
# Parquet row groups are the unit a streaming reader fetches: keep them around this size.
ROW_GROUP_BYTES = 64 * 2**20

_LINE = "`{text, start, end}`: text (str), start and end in seconds (float64)"

#: One description per column, with units and frame rates. The card lists every column of the
#: exported features from here (a column without an entry is an error).
FIELD_DOCS: dict[str, str] = {
    "id": "Song id: the raw folder name.",
    "song_id": "Id of the song the clip comes from (the `id` of the `songs` config).",
    "group": "Release group, from the folder `Songs_<group>/`: `2020`, `2021`, `2022` (Just Dance game year), "
    "`Test` (the official held-out songs), `Synth` (LMD-Synth).",
    "synthetic": "True for LMD-Synth songs (generated music, lyrics and dance; NOT real people dancing).",
    "has_audio": "True when the song folder had its `audio.wav`. False for the public JustLMD release (motion "
    "and lyrics only): `audio` is then None, and so are `music` (clips/sliced) and `audio_duration` (songs).",
    "fps": "Motion frame rate in frames per second (30).",
    "num_frames": "Number of motion frames T (`songs`: the number of frames in `smplfull.json`).",
    "betas": "SMPL shape coefficients (10,), float32, constant per song, as fitted by EasyMocap. Carried "
    "along only: joint positions use the mean SMPL skeleton.",
    "poses": "SMPL pose (T, 72) float32, axis-angle in radians, 24 joints x 3, joint-major; joint 0 is the "
    "global orientation in the y-up world (EasyMocap's camera-space `Rh` folded in).",
    "trans": "World position of the pelvis (joint 0), (T, 3) float32, metres, y-up, ground at y = 0, "
    "x/z centred on the song's mean.",
    "motion": "151-d motion features (T, 151) float32 at 30 fps: [0:4] foot contacts of l_ankle, r_ankle, "
    "l_foot, r_foot (1.0 where the joint moves less than 0.01 m to the next frame); [4:7] pelvis position "
    "in metres (= `trans`); [7:151] for each of the 24 joints the first two columns of its local rotation "
    "matrix (joint j at 7+6j:13+6j, `[R[:,0], R[:,1]]`; joint 0 = global orientation).",
    "audio": "Audio (`datasets.Audio`, decoded with torchcodec: `a['array']`, `a['sampling_rate']`). "
    "`songs`: the full, untrimmed track (the release: stereo 18 kHz WAV). `clips`/`sliced`: the excerpt "
    "under the clip's frames, 16-bit PCM WAV at the track's rate and channels. None where `has_audio` is False.",
    "audio_duration": "Length of the audio track in seconds; None where `has_audio` is False.",
    "motion_offset": "Seconds of audio at motion frame 0 = the first LRC timestamp t0; frame f is audio time "
    "t0 + f / fps.",
    "lyrics": f"Lyric lines {_LINE}. `songs`: every line of `lyrics.lrc`, sorted by start, on the audio's "
    "clock (a line ends where the next one starts, the last after 4 s, clipped to the audio; an empty text "
    "is a silence marker). Clips: the non-empty lines overlapping the window, clipped to it, times relative "
    "to the clip's first frame.",
    "words": f"Word timing {_LINE}, from enhanced LRC `<mm:ss.xx>` stamps; same clock as `lyrics`. Empty when "
    "the LRC has only line timing (the whole JustLMD release).",
    "start": "Audio time of the clip's first frame in seconds (t0 + start_frame / 30).",
    "start_frame": "Index of the clip's first frame in the song's motion.",
    "key": "The `sliced.json` key of the group (`mm:ss.xxx`, audio clock).",
    "text": "The `sliced.json` text of the group (the release's joined lyric lines).",
    "music": "35-d music features (T, 35) float32 at 30 fps (EDGE baseline, librosa at 15360 Hz, hop 512): "
    "[0] onset envelope, [1:21] MFCC, [21:33] chroma CENS, [33] onset-peak one-hot, [34] beat one-hot. "
    "Computed once per song on the full track (its first t0 mod 1/30 s dropped so that a feature frame is "
    "centred on motion frame 0) and sliced: row f is centred on motion frame f. Missing where `has_audio` is "
    "False: None (`clips`) or NaN with the numpy/torch formats; `sliced` rows decode it as a bare NaN, so "
    "test `has_audio`.",
    "line_index": "Per-frame index (T,) int32 into this row's `lyrics` of the line sung at that frame "
    "(frame f is `start + f / 30`), -1 where no line is sung.",
    # the aistpp config (justlmd.lmd_dataset.hub.aistpp_builder)
    "sequence": "AIST++ sequence name (`g{genre}_s{situation}_cAll_d{dancer}_m{music}_ch{choreo}`).",
    "first_frame": "Index (30 fps) of this piece's first frame in its sequence (a sequence is cut at a "
    "fitting glitch that could not be repaired).",
    "dancer": "AIST++ dancer id (`d01` ... `d30`).",
    "genre": "AIST++ genre code: BR break, PO pop, LO lock, MH middle hip-hop, LH LA-style hip-hop, HO house, "
    "WA waack, KR krump, JS street jazz, JB ballet jazz.",
    "situation": "`BM` basic dance (a short routine) or `FM` advanced / freestyle.",
    "bpm": "Tempo of the music danced to (constant), beats per minute.",
    "beat_phase": "Seconds from frame 0 to the first beat, estimated from the motion at the known tempo "
    "(kinematic beats folded modulo the beat period; AIST++'s music is not included).",
    "beat_plv": "Phase-locking value of the kinematic beats at that phase (0: none, 1: every one on it).",
    "repaired_frames": "Frames replaced by interpolation over a short fitting glitch.",
}

CONFIG_DOCS = {
    "songs": "one row per song: the whole motion, the full track and all timed lyrics",
    "clips": "fixed-length windows of the motion with the matching audio excerpt, music features and lyrics",
    "sliced": "the release's 6 s lyric-anchored groups of `sliced.json`, each a window starting at its key "
    "time, clipped to the motion",
    "aistpp": "AIST++ real dance (no audio, no lyrics): one row per clean piece of a sequence, floor at y = 0, "
    "beat phase estimated; test = the held-out dancers",
}


def _split_names(dataset_dict: datasets.DatasetDict) -> list[str]:
    names = [s for s in SPLIT_ORDER if s in dataset_dict]
    return names + sorted(s for s in dataset_dict if s not in SPLIT_ORDER)


def _audio_columns(features: datasets.Features) -> list[str]:
    return [k for k, v in features.items() if isinstance(v, datasets.Audio)]


def _estimate_bytes(ds: datasets.Dataset) -> int:
    """Arrow size plus the audio files that embedding will pull in."""
    total = int(ds.data.nbytes)
    for col in _audio_columns(ds.features):
        for chunk in ds.data.column(col).chunks:
            # Only the path of rows without bytes: never copy embedded audio into Python objects.
            no_bytes = chunk.field("bytes").is_null()
            for path in chunk.field("path").filter(no_bytes).to_pylist():
                if path and os.path.isfile(path):
                    total += os.path.getsize(path)
    return total


def _parse_size(size: int | str) -> int:
    if isinstance(size, int):
        return size
    from datasets.utils.py_utils import convert_file_size_to_int

    return int(convert_file_size_to_int(size))


def _write_shard(shard: datasets.Dataset, path: Path, rows_per_group: int) -> int:
    """Write one shard with embedded audio; returns the Arrow bytes written."""
    from datasets.table import embed_table_storage

    schema = shard.features.arrow_schema
    written = 0
    with pq.ParquetWriter(str(path), schema=schema) as writer:
        for table in shard.with_format("arrow").iter(batch_size=rows_per_group):
            table = embed_table_storage(table)
            table = (
                pa.Table.from_batches(table.to_batches(), schema=schema) if table.schema != schema else table
            )
            writer.write_table(table, row_group_size=rows_per_group)
            written += table.nbytes
    return written


def _size_category(n: int) -> str:
    for limit, name in (
        (1_000, "n<1K"),
        (10_000, "1K<n<10K"),
        (100_000, "10K<n<100K"),
        (1_000_000, "100K<n<1M"),
    ):
        if n < limit:
            return name
    return "n>1M"


@dataclass
class ConfigCard:
    """One configuration's part of a dataset card.

    Attributes:
        name: ``songs``, ``clips`` or ``sliced``.
        features: the exported features.
        splits: split name -> ``{"num_examples", "num_bytes", "num_shards"}``.
        params: build parameters to list (or None).
        data_dir: the folder of its shards inside the dataset folder (``data`` for a one-config
            export, the config name in an all-configs export).
    """

    name: str
    features: datasets.Features
    splits: dict[str, dict[str, int]]
    params: dict[str, Any] | None = None
    data_dir: str = "data"


def dataset_card(
    config_name: str,
    features: datasets.Features,
    splits: dict[str, dict[str, int]],
    synthetic: str,
    config_params: dict[str, Any] | None = None,
    pretty_name: str | None = None,
    license: str = "mit",
    source: str | None = None,
    audio: AudioStatus | None = None,
) -> str:
    """The ``README.md`` text of a one-config export: YAML front matter (``configs``,
    ``dataset_info``, licence, tags) and prose.

    ``splits`` maps split name -> ``{"num_examples", "num_bytes", "num_shards"}``; ``synthetic`` is
    ``"all"``, ``"some"`` or ``"none"`` (rows with ``synthetic=True``); ``audio`` says which songs
    have no audio (default: all have it).
    """
    return configs_card(
        [ConfigCard(config_name, features, splits, config_params)],
        synthetic,
        pretty_name=pretty_name,
        license=license,
        source=source,
        audio=audio,
    )


@dataclass
class AudioStatus:
    """Which songs of an export have audio: ``songs`` (all song ids) and ``without`` (ids of the
    songs built without ``audio.wav``)."""

    songs: list[str]
    without: list[str]

    @property
    def kind(self) -> str:
        """``"all"`` (every song has audio), ``"some"`` or ``"none"``."""
        if not self.without:
            return "all"
        return "none" if len(self.without) == len(self.songs) else "some"


def audio_status(dataset_dicts: Sequence[datasets.DatasetDict]) -> AudioStatus:
    """The :class:`AudioStatus` of built configs, from their ``has_audio`` column (a dataset without
    that column counts as having audio)."""
    have: dict[str, bool] = {}
    for dd in dataset_dicts:
        for ds in dd.values():
            if "has_audio" not in ds.features:
                continue
            id_col = "id" if "id" in ds.features else "song_id"
            for sid, flag in zip(ds.data.column(id_col).to_pylist(), ds.data.column("has_audio").to_pylist()):
                have[sid] = have.get(sid, True) and bool(flag)
    return AudioStatus(sorted(have), sorted(s for s, v in have.items() if not v))


def _audio_note(audio: AudioStatus) -> list[str]:
    if audio.kind == "all":
        return []
    what = (
        "**No song in this build has audio**"
        if audio.kind == "none"
        else f"**{len(audio.without)} of {len(audio.songs)} songs have no audio** ("
        + ", ".join(f"`{s}`" for s in audio.without[:20])
        + (f", and {len(audio.without) - 20} more" if len(audio.without) > 20 else "")
        + ")"
    )
    return [
        f"> **AUDIO MISSING.** {what}: {'the song' if audio.kind == 'none' else 'their'} folders carried "
        "motion and lyrics but no `audio.wav` (the public JustLMD release does not redistribute the music). "
        "Their rows have `has_audio = False`, `audio = None` and no music features (`music` missing in "
        "`clips`/`sliced`: test `has_audio`; `audio_duration = None` in `songs`). They serve motion + lyrics training (music dropped, as in classifier-free guidance "
        "training: `justlmd train` does this for such windows). To add the music, put each song's "
        "`audio.wav` into its folder (or `justlmd ingest --audio`) and rebuild; `justlmd prepare "
        "--require-audio` refuses songs without audio instead.",
        "",
    ]


def configs_card(
    parts: Sequence[ConfigCard],
    synthetic: str,
    pretty_name: str | None = None,
    license: str = "mit",
    source: str | None = None,
    audio: AudioStatus | None = None,
    default: str | None = None,
) -> str:
    """The ``README.md`` text of an export holding one or several configs (``parts``, in order;
    ``default`` is the config ``load_dataset`` picks without a name: the first part by default).

    The YAML ``configs:`` list gives each config its ``data_files`` per split
    (``<data_dir>/<split>-*``), so ``load_dataset(<folder or repo>, "<config>")`` selects one; the
    ``dataset_info`` (one entry per config, or a mapping for a single config) carries the features.
    """
    if not parts:
        raise ValueError("a dataset card needs at least one config")
    names = [p.name for p in parts]
    for p in parts:
        if p.name not in CONFIG_DOCS:
            raise ValueError(f"unknown config {p.name!r}: expected one of {sorted(CONFIG_DOCS)}")
        missing = [k for k in p.features if k not in FIELD_DOCS]
        if missing:
            raise ValueError(f"no description for the column(s) {missing}: add them to FIELD_DOCS")
    default = default or names[0]
    if default not in names:
        raise ValueError(f"default config {default!r} is not one of {names}")
    audio = audio or AudioStatus([], [])
    multi = len(parts) > 1
    is_synth = synthetic != "none"
    what = "LMD-Synth (SYNTHETIC)" if synthetic == "all" else "JustLMD"
    if pretty_name is None:
        pretty_name = what if multi else f"{what} — {names[0]}"
    front = _card_front_matter(parts, synthetic, pretty_name, license, default, names, multi, is_synth)
    out: list[str] = ["---", front.rstrip(), "---", "", f"# {pretty_name}", ""]
    if is_synth:
        share = (
            "EVERY ROW of this dataset comes"
            if synthetic == "all"
            else ("SOME ROWS of this dataset (those with `synthetic = True`) come")
        )
        out += [
            f"> **SYNTHETIC DATA.** {share} from **LMD-Synth**, generated by the JustLMD toolkit: the "
            "music is rendered from generated MIDI or taken from freely licensed recordings, the lyrics are "
            "generated text, and the dance is either procedurally generated SMPL motion (LMD-Synth 1 and 2) or "
            "composed from pieces of real AIST++ dancers warped onto the song's beats, with procedural keyword "
            "gestures (LMD-Synth 3; the raw folder's README says which). It is **not** motion capture of people "
            "dancing to these songs and **not** the JustLMD release. Use it to train and benchmark (its beats and "
            "lyric gestures are known by construction), never as evidence about real dance.",
            "",
        ]
    out += _audio_note(audio)
    out += _card_intro(parts, synthetic, names, multi)
    out += _card_usage(source, names, multi, default)
    out += _card_splits(parts, multi)
    out += _card_conventions_fields_licence(parts, multi, synthetic, license)
    return "\n".join(out)


def _card_front_matter(parts, synthetic: str, pretty_name: str, license: str, default: str, names, multi: bool,
                       is_synth: bool) -> str:  # fmt: skip
    """The card's YAML: names, licence, task, tags, size, the configs' data files and features."""
    tags = ["dance", "motion-generation", "3d-motion", "smpl", "music", "lyrics", "justlmd", "music-to-dance",
            "audio-to-motion"]  # fmt: skip
    if is_synth:
        tags.append("synthetic")
    total = max(sum(s["num_examples"] for s in p.splits.values()) for p in parts)
    infos = [
        {
            "config_name": p.name,
            "features": p.features._to_yaml_list(),
            "splits": [
                {"name": s, "num_bytes": int(v["num_bytes"]), "num_examples": int(v["num_examples"])}
                for s, v in p.splits.items()
            ],
            "dataset_size": int(sum(v["num_bytes"] for v in p.splits.values())),
        }
        for p in parts
    ]
    meta = {
        "pretty_name": pretty_name,
        "license": license,
        "language": ["en"],
        # The Hub has no music-to-motion task; text-to-3d covers lyrics -> 3D motion (the card says so).
        "task_categories": ["text-to-3d", "other"],
        "tags": tags,
        "size_categories": [_size_category(total)],
        "configs": [
            {
                "config_name": p.name,
                **({"default": True} if p.name == default else {}),
                "data_files": [{"split": s, "path": f"{p.data_dir}/{s}-*"} for s in p.splits],
            }
            for p in parts
        ],
        "dataset_info": infos if multi else infos[0],
    }
    front = yaml.safe_dump(meta, sort_keys=False, allow_unicode=True, width=1000)
    return front


def _card_intro(parts, synthetic: str, names: list[str], multi: bool) -> list[str]:
    """What the dataset is, how it was exported, and the task."""
    out: list[str] = []
    layout = (
        "exported by `justlmd prepare` from the raw folder layout (`Songs_*/<song>/audio.wav, lyrics.lrc, "
        "sliced.json, smplfull.json`)"
    )
    if names == ["aistpp"]:
        layout = "exported by `justlmd prepare --config aistpp` from an AIST++ folder (`motions/*.npz`)"
    if multi:
        listed = "; ".join(f"`{p.name}`: {CONFIG_DOCS[p.name]}" for p in parts)
        which = (
            f"the configurations of {'LMD-Synth' if synthetic == 'all' else 'the JustLMD dataset'} ({listed})"
        )
        intro = f"This dataset holds {which}, {layout}."
    else:
        dataset = "LMD-Synth" if synthetic == "all" else "the JustLMD dataset"
        if names == ["aistpp"]:
            dataset = "the JustLMD toolkit's AIST++ reader (real dancers, in the JustLMD `songs` schema)"
        intro = f"This is the `{names[0]}` configuration of {dataset} ({CONFIG_DOCS[names[0]]}), {layout}."
    if synthetic == "all":
        intro += (
            " LMD-Synth imitates the layout and features of JustLMD (Yin et al.), which pairs 3D dance motion "
            "fitted with EasyMocap to Just Dance videos with the songs' music and hand-timed English lyrics."
        )
    else:
        intro += (
            " JustLMD (Yin et al.) pairs 3D dance motion, fitted with EasyMocap to Just Dance videos, "
            "with the songs' music and hand-timed English lyrics."
        )
    if names == ["aistpp"]:
        intro = intro.split(" JustLMD (Yin et al.)")[0]
    out += [
        intro,
        "",
        "Task: music- and lyrics-driven 3D dance generation. The Hub lists no music-to-motion or "
        "audio-to-motion task category, so the card names `text-to-3d` (lyrics to 3D motion) and `other`, "
        "and tags `music-to-dance` / `audio-to-motion`.",
        "",
    ]
    return out


def _card_usage(source: str | None, names: list[str], multi: bool, default: str) -> list[str]:
    """Where it comes from and how to load it."""
    out: list[str] = []
    if source:
        out += [f"Source: {source}", ""]
    example = "clips" if "clips" in names else names[0]
    if multi:
        out += [
            "```python",
            "from datasets import load_dataset",
            f'ds = load_dataset("<this folder or repo id>", "{example}")  # one of: {", ".join(names)}; '
            "also streaming=True",
            'ds = ds.with_format("torch")                   # motion -> (T, 151) float32 tensors',
            "```",
            "",
            f"Without a config name, `load_dataset` returns the default config, `{default}`. A local folder "
            'is loaded by its path; a bare name such as `load_dataset("justlmd", ...)` means the folder '
            "`justlmd` in the working directory (a local folder of that name wins over a Hub repo id).",
            "",
        ]
    else:
        out += [
            "```python",
            "from datasets import load_dataset",
            'ds = load_dataset("<this folder or repo id>")  # also streaming=True',
            'ds = ds.with_format("torch")                   # motion -> (T, 151) float32 tensors',
            "```",
            "",
        ]
    return out


def _card_splits(parts, multi: bool) -> list[str]:
    """Rows and shards per split, how validation is chosen, the build parameters."""
    out: list[str] = []
    out += ["## Splits", ""]
    if multi:
        out += ["| config | split | rows | shards |", "|---|---|---:|---:|"]
        out += [
            f"| {p.name} | {s} | {v['num_examples']} | {v['num_shards']} |"
            for p in parts
            for s, v in p.splits.items()
        ]
    else:
        out += ["| split | rows | shards |", "|---|---:|---:|"]
        out += [f"| {s} | {v['num_examples']} | {v['num_shards']} |" for s, v in parts[0].splits.items()]
    out += [
        "",
        "`test` holds the official held-out songs (`Songs_Test/`). `validation` is a deterministic set of "
        "other songs: an explicit list, or the songs whose SHA-256(id) read as a fraction of 2^64 falls below "
        "the validation fraction. A split with no songs is omitted.",
        "",
    ]
    for p in parts:
        if p.params:
            label = f"Build parameters of `{p.name}`" if multi else "Build parameters"
            out += [f"{label}: " + ", ".join(f"`{k}={v!r}`" for k, v in p.params.items()) + ".", ""]
    return out


def _card_conventions_fields_licence(parts, multi: bool, synthetic: str, license: str) -> list[str]:
    """Frame rate, time, coordinates and skeleton; every field's type and meaning; licence and citation."""
    out: list[str] = []
    out += [
        "## Conventions",
        "",
        "- **Frame rate**: motion, music features and `line_index` are at **30 fps**.",
        "- **Time**: seconds. Motion frame 0 is the song's first LRC timestamp t0 on the audio's clock; frame f "
        "is audio time t0 + f / 30. `songs` rows keep every time on the audio's clock; clip rows give their "
        "`start` on the audio's clock and their lyric times relative to their first frame.",
        "- **Coordinates**: SMPL-native world, **y-up**, metres, right-handed, ground levelled at **y = 0** "
        "(the release's tilted monocular camera space is rotated 180 deg about x, the ground plane fitted "
        "through the feet is levelled and put at y = 0), x/z centred per song.",
        "- **Skeleton**: the 24 SMPL joints (0 pelvis, 1 l_hip, 2 r_hip, 3 spine1, 4 l_knee, 5 r_knee, "
        "6 spine2, 7 l_ankle, 8 r_ankle, 9 spine3, 10 l_foot, 11 r_foot, 12 neck, 13 l_collar, 14 r_collar, "
        "15 head, 16 l_shoulder, 17 r_shoulder, 18 l_elbow, 19 r_elbow, 20 l_wrist, 21 r_wrist, 22 l_hand, "
        "23 r_hand). **`trans` is the world position of the pelvis (joint 0)**; every other joint follows by "
        "forward kinematics with the mean SMPL rest offsets (`justlmd.lmd_dataset.core.kinematics`).",
        "",
        "## Fields",
        "",
    ]
    for p in parts:
        if multi:
            out += [f"### `{p.name}`", ""]
        out += ["| field | type | description |", "|---|---|---|"]
        for name, feat in p.features.items():
            out.append(f"| `{name}` | `{_type_str(feat)}` | {FIELD_DOCS[name]} |")
        out += [""]
    out += [
        "## Licence",
        "",
        f"`{license}`. "
        + (
            "LMD-Synth is generated by the toolkit."
            if synthetic == "all"
            else "The JustLMD release is distributed under the MIT licence; the songs' audio remains the "
            "property of its rights holders."
        ),
        "",
        "## Citation",
        "",
        "```bibtex",
        CITATION,
        "```",
        "",
    ]
    return out


def _type_str(feat: Any) -> str:
    if isinstance(feat, datasets.Array2D):
        return f"Array2D({tuple(feat.shape)}, {feat.dtype})".replace("None", "T")
    if isinstance(feat, datasets.Value):
        return feat.dtype
    if isinstance(feat, datasets.Audio):
        return "Audio"
    if isinstance(feat, datasets.List):
        inner = feat.feature
        if isinstance(inner, dict):
            return "List({" + ", ".join(inner) + "})"
        length = "" if feat.length == -1 else f", length={feat.length}"
        return f"List({_type_str(inner)}{length})"
    return type(feat).__name__


def _checked_splits(
    dataset_dict: datasets.DatasetDict, config_name: str
) -> tuple[list[str], datasets.DatasetDict]:
    if config_name not in CONFIG_DOCS:
        raise ValueError(f"unknown config {config_name!r}: expected one of {sorted(CONFIG_DOCS)}")
    splits = _split_names(dataset_dict)
    if not splits:
        raise ValueError(f"nothing to export: config {config_name!r} has no split")
    features = dataset_dict[splits[0]].features
    for s in splits[1:]:
        if dataset_dict[s].features != features:
            raise ValueError(f"split '{s}' has different features from split '{splits[0]}'")
    dataset_dict = datasets.DatasetDict(
        # A selected/filtered dataset keeps its whole table plus an index mapping: materialise it.
        {s: (d.flatten_indices() if d._indices is not None else d) for s, d in dataset_dict.items()}
    )
    return splits, dataset_dict


def _synthetic_share(dataset_dicts: Sequence[datasets.DatasetDict]) -> str:
    flags: list[bool] = [
        bool(v)
        for dd in dataset_dicts
        for ds in dd.values()
        if "synthetic" in ds.features
        for v in ds.data.column("synthetic").to_pylist()
    ]
    return "all" if flags and all(flags) else ("some" if any(flags) else "none")


def _write_config(
    dataset_dict: datasets.DatasetDict, splits: list[str], folder: Path, limit: int, bar
) -> dict[str, dict[str, int]]:
    """Write a config's splits as ``folder/<split>-0000i-of-0000N.parquet``; returns the split infos."""
    plan: list[tuple[str, int, int]] = []  # split, shards, rows per row group
    for s in splits:
        ds = dataset_dict[s]
        est = _estimate_bytes(ds)
        n = max(1, min(len(ds), math.ceil(est / limit))) if len(ds) else 1
        per_row = est / max(1, len(ds))
        plan.append((s, n, max(1, int(ROW_GROUP_BYTES // max(per_row, 1)))))
    bar.total = (bar.total or 0) + sum(p[1] for p in plan)
    bar.refresh()
    folder.mkdir(parents=True)
    info: dict[str, dict[str, int]] = {}
    for s, n, rows_per_group in plan:
        ds = dataset_dict[s]
        nbytes = 0
        for i in range(n):
            shard = ds.shard(num_shards=n, index=i, contiguous=True)
            nbytes += _write_shard(shard, folder / f"{s}-{i:05d}-of-{n:05d}.parquet", rows_per_group)
            bar.update(1)
        info[s] = {"num_examples": len(ds), "num_bytes": nbytes, "num_shards": n}
    return info


def export_to_hub_layout(
    dataset_dict: datasets.DatasetDict,
    out_dir: str | Path,
    config_name: str,
    *,
    max_shard_size: int | str = "500MB",
    overwrite: bool = False,
    config_params: dict[str, Any] | None = None,
    pretty_name: str | None = None,
    license: str = "mit",
    source: str | None = None,
    progress: bool = True,
) -> Path:
    """Write ``dataset_dict`` as Parquet shards + dataset card into ``out_dir`` (atomic).

    Args:
        dataset_dict: split name -> :class:`datasets.Dataset` (the builder's ``as_dataset()``).
        out_dir: the folder to create; must be absent or empty unless ``overwrite``.
        config_name: ``songs``, ``clips`` or ``sliced`` (the card's config name and docs).
        max_shard_size: upper bound on a shard's uncompressed size, audio included (bytes or
            ``"500MB"``); a split is cut into ``ceil(size / max_shard_size)`` shards of contiguous rows.
        config_params: build parameters to list in the card.
        pretty_name, license, source: card fields.
        progress: show a tqdm bar over shards.

    Returns:
        ``out_dir``. On any failure nothing is left at ``out_dir`` (an existing folder replaced
        with ``overwrite`` is kept as it was). See :func:`export_configs_to_hub_layout` for one
        folder holding several configs.
    """
    from tqdm.auto import tqdm

    splits, dataset_dict = _checked_splits(dataset_dict, config_name)
    limit = _parse_size(max_shard_size)
    if limit <= 0:
        raise ValueError(f"max_shard_size must be > 0, got {max_shard_size!r}")
    out_dir = Path(out_dir)
    synthetic = _synthetic_share([dataset_dict])
    with atomic_dir(out_dir, overwrite=overwrite) as tmp:
        bar = tqdm(total=0, desc=f"export {config_name}", unit="shard", disable=not progress)
        try:
            info = _write_config(dataset_dict, splits, tmp / "data", limit, bar)
        finally:
            bar.close()
        card = dataset_card(
            config_name,
            dataset_dict[splits[0]].features,
            info,
            synthetic,
            config_params=config_params,
            pretty_name=pretty_name,
            license=license,
            source=source,
            audio=audio_status([dataset_dict]),
        )
        (tmp / "README.md").write_text(card, encoding="utf-8")
    return out_dir


def export_configs_to_hub_layout(
    configs: Mapping[str, datasets.DatasetDict],
    out_dir: str | Path,
    *,
    default_config: str | None = None,
    max_shard_size: int | str = "500MB",
    overwrite: bool = False,
    config_params: Mapping[str, dict[str, Any]] | None = None,
    pretty_name: str | None = None,
    license: str = "mit",
    source: str | None = None,
    progress: bool = True,
) -> Path:
    """Write several configs into ONE dataset folder (atomic), the layout of a Hub dataset repo::

        <out_dir>/README.md                                    card; YAML ``configs:`` lists each
                                                               config's ``data_files`` per split
        <out_dir>/<config>/<split>-00000-of-0000N.parquet      shards, audio bytes embedded

    ``datasets.load_dataset(str(out_dir), "clips")`` (or the repo id once pushed) then loads one
    config with the builder's features; without a name it loads ``default_config`` (default: the
    first of ``configs``).

    Args:
        configs: config name (``songs``, ``clips``, ``sliced``) -> its built :class:`datasets.DatasetDict`.
        config_params: config name -> build parameters to list in the card.
        others: as :func:`export_to_hub_layout`.
    """
    from tqdm.auto import tqdm

    if not configs:
        raise ValueError("nothing to export: no config")
    checked = {name: _checked_splits(dd, name) for name, dd in configs.items()}
    limit = _parse_size(max_shard_size)
    if limit <= 0:
        raise ValueError(f"max_shard_size must be > 0, got {max_shard_size!r}")
    out_dir = Path(out_dir)
    dicts = [dd for _, dd in checked.values()]
    synthetic = _synthetic_share(dicts)
    params = dict(config_params or {})
    parts: list[ConfigCard] = []
    with atomic_dir(out_dir, overwrite=overwrite) as tmp:
        bar = tqdm(total=0, desc="export", unit="shard", disable=not progress)
        try:
            for name, (splits, dd) in checked.items():
                info = _write_config(dd, splits, tmp / name, limit, bar)
                parts.append(ConfigCard(name, dd[splits[0]].features, info, params.get(name), data_dir=name))
        finally:
            bar.close()
        card = configs_card(
            parts,
            synthetic,
            pretty_name=pretty_name,
            license=license,
            source=source,
            audio=audio_status(dicts),
            default=default_config,
        )
        (tmp / "README.md").write_text(card, encoding="utf-8")
    return out_dir
