# The bundled default model: the tiny denoiser trained on LMD-Synth 2 (synthetic dances and
# lyrics; MIDI-rendered songs plus real recordings) with the beat-aware music features.
# bash scripts/fetch_music.sh                      # the real recordings (Debian packages)
# justlmd synth --out data/lmd-synth2 --hours 1 --music data/music/train --seed 2
# OMP_NUM_THREADS=1 justlmd train --config lmd_synth2_tiny   (resume: add resume=latest)
output_dir: runs/lmd-synth2-tiny
seed: 0
max_steps: 12000
time_limit_minutes: 80
batch_size: 32
learning_rate: 4.0e-4
weight_decay: 0.02
warmup_steps: 300
ema_decay: 0.999
drop_music_prob: 0.2
drop_lyrics_prob: 0.3
log_every: 50
val_every: 500
val_batches: 8
checkpoint_every: 500
keep_checkpoints: 3
early_stopping_patience: 4
early_stopping_min_delta: 0.005
sample_steps: 20
data:
  data_dir: data/lmd-synth2
  config: clips
  clip_frames: 150
  stride_frames: 15
  validation_fraction: 0.1
  music_recipe: beat41
model:
  preset: tiny          # 2.2 M parameters, temporal patches of 3 frames
  overrides:
    dropout: 0.0
