"""LMD-Synth music: pop-song MIDI arrangements with exactly known beats, rendered offline.

A song is planned on a bar grid (4/4, constant tempo 80-160 BPM): a short silent lead-in, then
sections (intro, verse, chorus, bridge, outro) that repeat. Each section type has one melody and
one chord progression per song, so every chorus is musically the same phrase (the lyrics of the
repeats vary; see ``justlmd.lmd_dataset.synth.lyrics``). The arrangement is written with ``pretty_midi``:
drums on the General MIDI percussion channel (10), a bass line, chords or pads and a lead
melody, in one of several grooves and instrument sets. It is rendered to WAV by the system
``fluidsynth`` command with the small General MIDI soundfont shipped inside ``pretty_midi``
(``TimGM6mb.sf2``), giving the release's audio format: stereo, 18 kHz, 16-bit PCM.

Beat ``k`` of the song sits at ``lead_in + k * 60 / tempo`` seconds on the audio's clock, exactly
(MIDI note-on times); the kick or snare of every groove sounds on each beat, so the audio's beats
are what a listener or a beat tracker hears.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..core.io_utils import atomic_path

SAMPLE_RATE = 18000  # the release's audio.wav rate
BEATS_PER_BAR = 4
MIN_TEMPO, MAX_TEMPO = 80.0, 160.0
SECTION_NAMES = ("intro", "verse", "chorus", "bridge", "outro")
VOCAL_SECTIONS = ("verse", "chorus", "bridge")
TAIL_SECONDS = 1.0  # after the last bar: the final chord and cymbal ring out

MAJOR = (0, 2, 4, 5, 7, 9, 11)
MINOR = (0, 2, 3, 5, 7, 8, 10)
# Chord progressions as 0-based scale degrees, one chord per bar.
PROGRESSIONS = {
    "major": ((0, 4, 5, 3), (0, 5, 3, 4), (5, 3, 0, 4), (0, 3, 4, 3), (3, 0, 4, 5), (0, 3, 5, 4)),
    "minor": ((0, 5, 2, 6), (0, 3, 4, 0), (0, 6, 5, 6), (0, 5, 3, 4), (5, 6, 0, 0), (0, 2, 3, 4)),
}

# Drum grooves on a 16-step (sixteenth-note) bar: lists of steps per drum. Every groove has a
# kick or a snare/clap on each of the 4 beats (steps 0, 4, 8, 12), which keeps the beat audible.
KICK, SNARE, CLAP, HAT, OPEN_HAT, CRASH, RIDE, TOM_LO, TOM_MID, TOM_HI, SHAKER = (
    36,
    38,
    39,
    42,
    46,
    49,
    51,
    45,
    47,
    50,
    70,
)
GROOVES: dict[str, dict[int, tuple[int, ...]]] = {
    "four_on_floor": {
        KICK: (0, 4, 8, 12),
        CLAP: (4, 12),
        HAT: (2, 6, 10, 14),
        SHAKER: (1, 3, 5, 7, 9, 11, 13, 15),
    },
    "rock": {KICK: (0, 8, 10), SNARE: (4, 12), HAT: (0, 2, 4, 6, 8, 10, 12, 14)},
    "funk": {KICK: (0, 3, 8, 11), SNARE: (4, 12), HAT: tuple(range(16))},
    "pop": {KICK: (0, 6, 8), SNARE: (4, 12), CLAP: (4, 12), HAT: (0, 2, 4, 6, 8, 10, 12, 14)},
    "disco": {KICK: (0, 4, 8, 12), SNARE: (4, 12), OPEN_HAT: (2, 6, 10, 14), HAT: (0, 4, 8, 12)},
    "boombap": {KICK: (0, 7, 8, 10), SNARE: (4, 12), HAT: (0, 2, 4, 6, 8, 10, 12, 14)},
}
# Bass rhythms: (step, length in steps, octave offset).
BASS_PATTERNS = {
    "quarters": ((0, 3, 0), (4, 3, 0), (8, 3, 0), (12, 3, 0)),
    "eighths": tuple((s, 2, 0) for s in range(0, 16, 2)),
    "octaves": tuple((s, 2, 12 * ((s // 2) % 2)) for s in range(0, 16, 2)),
    "syncopated": ((0, 3, 0), (3, 2, 0), (6, 2, 0), (8, 3, 0), (11, 2, 12), (14, 2, 0)),
    "root_fifth": ((0, 4, 0), (4, 2, 7), (8, 4, 0), (12, 2, 7), (14, 2, 12)),
}
# General MIDI programs (0-based) per role.
PROGRAMS = {
    "bass": (33, 34, 38, 39, 35),
    "chords": (0, 4, 5, 16, 24, 48, 50, 89, 90, 61),
    "lead": (80, 81, 73, 56, 65, 11, 12, 54, 71, 62),
}
CHORD_STYLES = ("pad", "stabs", "arpeggio", "quarters")


@dataclass(frozen=True)
class Section:
    """A section of the song on the bar grid; times in seconds on the audio clock."""

    name: str
    start_bar: int
    num_bars: int
    start: float
    end: float

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class SongPlan:
    """Everything that fixes a song's music (and its timeline).

    Attributes:
        tempo: beats per minute (constant).
        lead_in: seconds of silence before beat 0.
        num_bars: bars of music (4 beats each) after the lead-in.
        sections: the form, in order, covering bars 0..num_bars.
        key: tonic pitch class (0 = C); mode: "major" or "minor".
        groove, bass_pattern, chord_style: arrangement choices (keys of the tables above).
        programs: General MIDI program per role ("bass", "chords", "lead").
        progressions: chord progression (scale degrees, one per bar) per section name.
    """

    tempo: float
    lead_in: float
    num_bars: int
    sections: list[Section]
    key: int
    mode: str
    groove: str
    bass_pattern: str
    chord_style: str
    programs: dict[str, int]
    progressions: dict[str, tuple[int, ...]]
    swing: float = 0.0
    melody_seed: int = 0
    extra: dict = field(default_factory=dict)
    # Real recordings: the estimated beat grid (seconds of beats 0..num_beats, one more than
    # num_beats so the last bar has an end) replaces the constant-tempo grid, and ``energy``
    # (loudness per beat, 0..1) drives how big the dancer moves. Both None for MIDI songs.
    beat_grid: np.ndarray | None = None
    energy: np.ndarray | None = None
    source: str = "midi"  # "midi" (rendered, exact beats) or "recording" (estimated beats)

    @property
    def seconds_per_beat(self) -> float:
        """Mean seconds per beat (exact for MIDI songs)."""
        return 60.0 / self.tempo

    @property
    def seconds_per_bar(self) -> float:
        return BEATS_PER_BAR * self.seconds_per_beat

    @property
    def num_beats(self) -> int:
        return self.num_bars * BEATS_PER_BAR

    @property
    def music_end(self) -> float:
        """Time of the end of the last bar, seconds."""
        return self.bar_time(self.num_bars)

    @property
    def duration(self) -> float:
        """Length of the audio, seconds (MIDI: the last bar plus a short ring-out)."""
        if self.source == "recording":
            return float(self.extra.get("audio_seconds", self.music_end))
        return self.music_end + TAIL_SECONDS

    def beat_time(self, k: float) -> float:
        """Seconds of (fractional) beat ``k``; beyond an estimated grid, its end tempos continue."""
        return float(self.beat_time_array(np.asarray([k], dtype=np.float64))[0])

    def beat_time_array(self, k: np.ndarray) -> np.ndarray:
        """Seconds of the (fractional) beat indices ``k`` (any shape)."""
        k = np.asarray(k, dtype=np.float64)
        if self.beat_grid is None:
            return self.lead_in + k * self.seconds_per_beat
        g = np.asarray(self.beat_grid, dtype=np.float64)
        idx = np.arange(len(g), dtype=np.float64)
        out = np.interp(k, idx, g)
        lo, hi = k < 0, k > idx[-1]
        out = np.where(lo, g[0] + k * (g[1] - g[0]), out)
        return np.where(hi, g[-1] + (k - idx[-1]) * (g[-1] - g[-2]), out)

    def beat_phase(self, times: np.ndarray) -> np.ndarray:
        """Fractional beat index ("beats since beat 0") of each time (seconds), any shape: the
        inverse of :meth:`beat_time_array`. Integer values are on the beats."""
        t = np.asarray(times, dtype=np.float64)
        if self.beat_grid is None:
            return (t - self.lead_in) / self.seconds_per_beat
        g = np.asarray(self.beat_grid, dtype=np.float64)
        idx = np.arange(len(g), dtype=np.float64)
        out = np.interp(t, g, idx)
        out = np.where(t < g[0], (t - g[0]) / (g[1] - g[0]), out)
        return np.where(t > g[-1], idx[-1] + (t - g[-1]) / (g[-1] - g[-2]), out)

    def bar_time(self, b: float) -> float:
        return self.beat_time(b * BEATS_PER_BAR)

    def beat_times(self) -> np.ndarray:
        """(num_beats,) float64 seconds of every beat (4 per bar) on the audio clock."""
        return self.beat_time_array(np.arange(self.num_beats))

    def downbeat_times(self) -> np.ndarray:
        """(num_bars,) float64 seconds of every bar's first beat."""
        return self.beat_time_array(np.arange(self.num_bars) * BEATS_PER_BAR)

    def energy_at_beats(self, k: np.ndarray) -> np.ndarray:
        """Loudness (0..1) at (fractional) beat indices ``k``; 0.7 everywhere for MIDI songs."""
        k = np.asarray(k, dtype=np.float64)
        if self.energy is None:
            return np.full(k.shape, 0.7)
        e = np.asarray(self.energy, dtype=np.float64)
        return np.interp(k, np.arange(len(e), dtype=np.float64), e)


# ----------------------------------------------------------------------------------------------
# Planning


def _form(total_bars: int, rng: np.random.Generator) -> list[tuple[str, int]]:
    """Section names and lengths (bars) summing to ``total_bars``."""
    if total_bars < 8:
        raise ValueError(f"a song needs at least 8 bars, got {total_bars} (raise the duration)")
    intro = 1 if total_bars < 16 else int(rng.choice([2, 4])) if total_bars >= 40 else 2
    outro = 1 if total_bars < 16 else 2
    middle = total_bars - intro - outro
    unit = 4 if middle < 40 else 8
    cycle = ["verse", "chorus", "verse", "chorus", "bridge", "chorus", "verse", "chorus", "chorus"]
    parts: list[tuple[str, int]] = [("intro", intro)]
    i = 0
    left = middle
    while left >= 4:
        name = cycle[i % len(cycle)]
        n = 4 if name == "bridge" else unit
        if n > left:
            n = 4
        parts.append((name, n))
        left -= n
        i += 1
    # Fewer than 4 bars left over: a longer outro (dance ending), never a half section.
    parts.append(("outro", outro + left))
    return parts


def plan_song(
    rng: np.random.Generator, duration_s: float, tempo: float | None = None, melody_seed: int | None = None
) -> SongPlan:
    """Draw a song of about ``duration_s`` seconds (whole bars, so within half a bar).

    Raises:
        ValueError: a duration too short for 8 bars at the drawn tempo, or a tempo out of range.
    """
    if not np.isfinite(duration_s) or duration_s <= 0:
        raise ValueError(f"duration_s must be a positive number of seconds, got {duration_s!r}")
    if tempo is None:
        tempo = float(np.round(rng.uniform(MIN_TEMPO, MAX_TEMPO)))
    if not MIN_TEMPO <= tempo <= MAX_TEMPO:
        raise ValueError(f"tempo must be within {MIN_TEMPO:g}-{MAX_TEMPO:g} BPM, got {tempo}")
    lead_in = float(np.round(rng.uniform(0.2, 0.8), 3))
    spbar = BEATS_PER_BAR * 60.0 / tempo
    total_bars = int(round((duration_s - lead_in - TAIL_SECONDS) / spbar))
    total_bars = max(total_bars, 8)
    form = _form(total_bars, rng)
    sections = []
    bar = 0
    for name, n in form:
        sections.append(Section(name, bar, n, lead_in + bar * spbar, lead_in + (bar + n) * spbar))
        bar += n
    mode = str(rng.choice(["major", "minor"]))
    progs = PROGRESSIONS[mode]
    picks = rng.choice(len(progs), size=3, replace=False)
    progressions = {
        "verse": progs[picks[0]],
        "chorus": progs[picks[1]],
        "bridge": progs[picks[2]],
    }
    progressions["intro"] = progressions["chorus"]
    progressions["outro"] = progressions["chorus"]
    groove = str(rng.choice(sorted(GROOVES)))
    return SongPlan(
        tempo=float(tempo),
        lead_in=lead_in,
        num_bars=bar,
        sections=sections,
        key=int(rng.integers(0, 12)),
        mode=mode,
        groove=groove,
        bass_pattern=str(rng.choice(sorted(BASS_PATTERNS))),
        chord_style=str(rng.choice(CHORD_STYLES)),
        programs={role: int(rng.choice(p)) for role, p in PROGRAMS.items()},
        progressions=progressions,
        swing=float(rng.choice([0.0, 0.0, 0.12])) if groove in ("boombap", "funk") else 0.0,
        melody_seed=int(rng.integers(0, 2**31 - 1)) if melody_seed is None else int(melody_seed),
    )


# ----------------------------------------------------------------------------------------------
# Arrangement


def _scale(plan: SongPlan) -> tuple[int, ...]:
    return MAJOR if plan.mode == "major" else MINOR


def _chord_pitches(plan: SongPlan, degree: int, base: int) -> list[int]:
    """Triad on ``degree`` of the key, root placed at or above MIDI pitch ``base``."""
    scale = _scale(plan)
    pcs = [(plan.key + scale[(degree + k) % 7]) % 12 for k in (0, 2, 4)]
    root = base + (pcs[0] - base) % 12
    out = [root]
    for pc in pcs[1:]:
        p = out[-1] + (pc - out[-1]) % 12
        out.append(p)
    return out


def _melody_for(
    plan: SongPlan, section: str, rng: np.random.Generator
) -> list[tuple[float, float, int, int]]:
    """A 4-bar melody for a section type: (start step, length steps, pitch, velocity), steps are
    sixteenths from the phrase start. Bars 1-2 state a motif, bars 3-4 repeat it with a new ending."""
    scale = _scale(plan)
    prog = plan.progressions[section]
    # Rhythm cells of one bar (lengths in sixteenths, negative = rest), summing to 16.
    cells = [
        (4, 4, 4, 4),
        (2, 2, 4, 2, 2, 4),
        (4, 2, 2, 8),
        (6, 2, 4, 4),
        (2, 2, 2, 2, 4, -4),
        (-2, 2, 4, 2, 6),
        (8, 4, 4),
        (4, -2, 2, 4, 4),
        (3, 3, 2, 4, 4),
    ]
    motif_cells = [cells[i] for i in rng.choice(len(cells), size=2)]
    ending_cell = cells[int(rng.integers(len(cells)))]
    low = 67 + (plan.key % 12) % 5
    # Scale-degree walk, starting on a chord tone.
    deg = int(rng.choice([0, 2, 4])) + 7
    notes: list[tuple[float, float, int, int]] = []

    def pitch_of(d: int) -> int:
        return low + 12 * (d // 7) + scale[d % 7] - scale[0]

    bar_cells = [motif_cells[0], motif_cells[1], motif_cells[0], ending_cell]
    motif_degrees: list[int] = []
    for bar, cell in enumerate(bar_cells):
        step = 0
        chord_root = prog[bar % len(prog)]
        for j, length in enumerate(cell):
            if length < 0:
                step += -length
                continue
            if bar == 2 and j < len(motif_degrees):
                d = motif_degrees[j]
            else:
                if step == 0:  # strong beat: a chord tone near the current degree
                    tones = [chord_root + k + 7 * o for k in (0, 2, 4) for o in (0, 1, 2)]
                    d = min(tones, key=lambda t: (abs(t - deg), t))
                else:
                    d = deg + int(rng.choice([-2, -1, -1, 1, 1, 2, 0]))
                d = int(np.clip(d, 5, 16))
            if bar == 0:
                motif_degrees.append(d)
            deg = d
            vel = int(np.clip(88 + (8 if step % 8 == 0 else 0) + rng.integers(-6, 7), 40, 120))
            notes.append((bar * 16 + step, length * 0.9, pitch_of(d), vel))
            step += length
    return notes


def build_midi(plan: SongPlan):
    """The arrangement as a ``pretty_midi.PrettyMIDI`` (drums, bass, chords, lead)."""
    import pretty_midi

    rng = np.random.default_rng(plan.melody_seed)
    spb = plan.seconds_per_beat
    step_s = spb / 4.0
    midi = pretty_midi.PrettyMIDI(initial_tempo=plan.tempo)
    drums = pretty_midi.Instrument(program=0, is_drum=True, name="drums")
    bass = pretty_midi.Instrument(program=plan.programs["bass"], name="bass")
    chords = pretty_midi.Instrument(program=plan.programs["chords"], name="chords")
    lead = pretty_midi.Instrument(program=plan.programs["lead"], name="lead")
    melodies = {name: _melody_for(plan, name, rng) for name in VOCAL_SECTIONS}
    groove = GROOVES[plan.groove]

    def t_of(bar: int, step: float) -> float:
        swing = plan.swing * step_s if int(step) % 2 == 1 else 0.0
        return plan.bar_time(bar) + step * step_s + swing

    def add(inst, pitch: int, bar: int, step: float, length_steps: float, vel: int) -> None:
        start = t_of(bar, step)
        end = start + max(length_steps * step_s, 0.05)
        inst.notes.append(pretty_midi.Note(int(np.clip(vel, 1, 127)), int(pitch), start, end))

    for sec in plan.sections:
        prog = plan.progressions[sec.name]
        for b in range(sec.num_bars):
            bar = sec.start_bar + b
            chord_deg = prog[b % len(prog)]
            last_bar_of_section = b == sec.num_bars - 1
            # ---- drums
            energy = {"intro": 0.7, "verse": 0.85, "chorus": 1.0, "bridge": 0.8, "outro": 0.75}[sec.name]
            if sec.name == "outro":
                energy *= 1.0 - 0.4 * b / max(1, sec.num_bars)
            for drum, steps in groove.items():
                if sec.name == "intro" and drum in (SNARE, CLAP) and b < sec.num_bars - 1:
                    continue  # the intro builds up: kick + hats first
                for s in steps:
                    if last_bar_of_section and s >= 12 and drum in (HAT, OPEN_HAT, SHAKER):
                        continue
                    base_vel = {KICK: 112, SNARE: 104, CLAP: 100, HAT: 70, OPEN_HAT: 72, SHAKER: 50}.get(
                        drum, 90
                    )
                    accent = 10 if s % 4 == 0 else 0
                    add(drums, drum, bar, s, 1, int(energy * (base_vel + accent) + rng.integers(-5, 6)))
            if b == 0 and sec.name in ("chorus", "verse", "bridge", "outro"):
                add(drums, CRASH, bar, 0, 4, int(100 * energy))
            if last_bar_of_section and sec.name != "outro":
                # A tom fill on the last beat keeps the beat (toms on 12 and 14 steps).
                for s, tom in ((12, TOM_HI), (13, TOM_MID), (14, TOM_MID), (15, TOM_LO)):
                    add(drums, tom, bar, s, 1, int(95 * energy))
            # ---- bass
            if sec.name != "intro" or b >= sec.num_bars // 2:
                root = _chord_pitches(plan, chord_deg, 33)[0]
                pattern = BASS_PATTERNS["quarters" if sec.name in ("intro", "outro") else plan.bass_pattern]
                for s, length, octave in pattern:
                    add(bass, root + octave, bar, s, length, int(energy * 100 + rng.integers(-6, 7)))
            # ---- chords
            triad = _chord_pitches(plan, chord_deg, 55)
            style = "pad" if sec.name in ("intro", "outro") else plan.chord_style
            cvel = int(energy * 72)
            if style == "pad":
                for p in triad:
                    add(chords, p, bar, 0, 15.5, cvel)
            elif style == "stabs":
                for s in (2, 6, 10, 14):
                    for p in triad:
                        add(chords, p, bar, s, 1.5, cvel + 6)
            elif style == "arpeggio":
                seq = [triad[0], triad[1], triad[2], triad[0] + 12, triad[2], triad[1]]
                for k, s in enumerate(range(0, 16, 2)):
                    add(chords, seq[k % len(seq)], bar, s, 2, cvel)
            else:  # quarters
                for s in (0, 4, 8, 12):
                    for p in triad:
                        add(chords, p, bar, s, 3, cvel)
            # ---- lead melody: the section's 4-bar phrase, repeated
            if sec.name in melodies:
                phrase_bar = b % 4
                for start, length, pitch, vel in melodies[sec.name]:
                    if phrase_bar * 16 <= start < (phrase_bar + 1) * 16:
                        add(lead, pitch, bar, start - phrase_bar * 16, length, int(vel * energy))
    # Final chord and crash on the downbeat after the last bar.
    end_bar = plan.num_bars
    add(drums, CRASH, end_bar, 0, 4, 90)
    add(drums, KICK, end_bar, 0, 1, 100)
    for p in _chord_pitches(plan, plan.progressions["outro"][0], 55):
        add(chords, p, end_bar, 0, 3.5, 70)
    add(bass, _chord_pitches(plan, plan.progressions["outro"][0], 33)[0], end_bar, 0, 3.5, 90)
    midi.instruments.extend([drums, bass, chords, lead])
    return midi


# ----------------------------------------------------------------------------------------------
# Rendering


def soundfont_path() -> Path:
    """The General MIDI soundfont inside the ``pretty_midi`` package (``TimGM6mb.sf2``)."""
    import pretty_midi

    path = Path(pretty_midi.__file__).resolve().parent / "TimGM6mb.sf2"
    if not path.is_file():
        raise FileNotFoundError(f"soundfont not found: {path} (reinstall pretty_midi)")
    return path


def _fluidsynth_exe() -> str:
    exe = shutil.which("fluidsynth")
    if exe is None:
        raise FileNotFoundError(
            "the 'fluidsynth' command is not installed (Debian: apt-get install fluidsynth); "
            "it renders LMD-Synth's MIDI to audio"
        )
    return exe


def render_midi(
    midi, sample_rate: int = SAMPLE_RATE, soundfont: str | os.PathLike | None = None
) -> np.ndarray:
    """Render a ``PrettyMIDI`` through the fluidsynth CLI: float32 (N, 2) stereo at ``sample_rate``."""
    import soundfile as sf

    sf2 = Path(soundfont) if soundfont is not None else soundfont_path()
    exe = _fluidsynth_exe()
    with tempfile.TemporaryDirectory(prefix="lmdsynth-") as tmp:
        mid = Path(tmp) / "song.mid"
        wav = Path(tmp) / "song.wav"
        midi.write(str(mid))
        cmd = [
            exe, "-ni", "-q", "-o", "audio.file.format=float", "-o", "synth.cpu-cores=1",
            "-g", "0.5", "-r", str(int(sample_rate)), "-F", str(wav), str(sf2), str(mid),
        ]  # fmt: skip
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False)
        if proc.returncode != 0 or not wav.is_file():
            raise RuntimeError(f"fluidsynth failed ({proc.returncode}): {proc.stderr.strip()[:300]}")
        audio, sr = sf.read(str(wav), dtype="float32", always_2d=True)
    if sr != sample_rate:
        raise RuntimeError(f"fluidsynth wrote {sr} Hz, expected {sample_rate} Hz")
    if audio.shape[1] == 1:
        audio = np.repeat(audio, 2, axis=1)
    return audio[:, :2]


def fit_length(audio: np.ndarray, num_samples: int) -> np.ndarray:
    """Trim or zero-pad (N, C) audio to ``num_samples`` rows, with a 50 ms fade at a trim."""
    if len(audio) >= num_samples:
        out = audio[:num_samples].copy()
        fade = min(num_samples, int(0.05 * SAMPLE_RATE))
        out[num_samples - fade :] *= np.linspace(1.0, 0.0, fade, dtype=out.dtype)[:, None]
        return out
    pad = np.zeros((num_samples - len(audio), audio.shape[1]), dtype=audio.dtype)
    return np.concatenate([audio, pad], 0)


def normalize_peak(audio: np.ndarray, peak: float = 0.89) -> np.ndarray:
    m = float(np.abs(audio).max()) if audio.size else 0.0
    return audio if m < 1e-9 else (audio * (peak / m)).astype(np.float32)


def speak(text: str, seconds: float, voice: str = "en-us", pitch: int = 50) -> np.ndarray:
    """``text`` spoken by espeak-ng, fitted into ``seconds``: float32 mono at ``SAMPLE_RATE``."""
    import soundfile as sf
    from scipy.signal import resample_poly

    exe = shutil.which("espeak-ng")
    if exe is None:
        raise FileNotFoundError("the 'espeak-ng' command is not installed (needed for --vocals)")
    words = max(1, len(text.split()))
    wpm = int(np.clip(60.0 * words / max(0.5, 0.8 * seconds), 110, 260))
    with tempfile.TemporaryDirectory(prefix="lmdvox-") as tmp:
        wav = Path(tmp) / "line.wav"
        cmd = [exe, "-v", voice, "-s", str(wpm), "-p", str(int(pitch)), "-w", str(wav), text]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60, check=False)
        if proc.returncode != 0 or not wav.is_file():
            raise RuntimeError(f"espeak-ng failed ({proc.returncode}): {proc.stderr.strip()[:200]}")
        y, sr = sf.read(str(wav), dtype="float32", always_2d=True)
    y = y.mean(1)
    g = np.gcd(int(sr), SAMPLE_RATE)
    y = resample_poly(y, SAMPLE_RATE // g, int(sr) // g).astype(np.float32)
    return y[: int(seconds * SAMPLE_RATE)]


def render_song(
    plan: SongPlan,
    path: str | os.PathLike,
    vocals: list[tuple[str, float, float]] | None = None,
    soundfont: str | os.PathLike | None = None,
) -> Path:
    """Render ``plan`` to ``path`` (stereo 16-bit PCM WAV at 18 kHz, atomically).

    Args:
        plan: the song.
        path: output ``.wav``.
        vocals: optional ``(text, start, end)`` lines (seconds) spoken by espeak-ng over the mix.
        soundfont: a General MIDI ``.sf2``; defaults to pretty_midi's ``TimGM6mb.sf2``.
    """
    import soundfile as sf

    audio = render_midi(build_midi(plan), SAMPLE_RATE, soundfont)
    audio = fit_length(audio, int(round(plan.duration * SAMPLE_RATE)))
    audio = normalize_peak(audio, 0.7)
    if vocals:
        voice_track = np.zeros(len(audio), dtype=np.float32)
        for text, start, end in vocals:
            y = speak(text, end - start, pitch=40 + (plan.key * 5) % 30)
            a = int(round(start * SAMPLE_RATE))
            b = min(len(voice_track), a + len(y))
            voice_track[a:b] += y[: b - a]
        voice_track = normalize_peak(voice_track, 0.6) if np.abs(voice_track).max() > 0 else voice_track
        audio = audio + voice_track[:, None]
    audio = normalize_peak(audio, 0.89)
    path = Path(path)
    with atomic_path(path) as tmp:
        sf.write(str(tmp), audio, SAMPLE_RATE, subtype="PCM_16", format="WAV")
    return path
