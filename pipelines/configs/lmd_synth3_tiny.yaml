# The bundled default model: the tiny denoiser fine-tuned on LMD-Synth 3 (real AIST++ dancers
# warped onto MIDI songs and real recordings, synthetic lyrics with composited keyword gestures),
# starting from the LMD-Synth 2 model (its beat41 music pathway and gestures).
# bash scripts/fetch_music.sh                      # the real recordings (Debian packages)
# justlmd synth --out data/lmd-synth3 --hours 1 --music data/music/train --aistpp ../shared/aistpp \
#   --seed 3 --keyword-rate 0.3                   # AIST++: CC BY 4.0, credit required
# OMP_NUM_THREADS=1 justlmd train --config lmd_synth3_tiny   (resume: add resume=latest)
output_dir: runs/lmd-synth3-tiny
seed: 0
max_steps: 8000
time_limit_minutes: 38
batch_size: 32
learning_rate: 3.0e-4
weight_decay: 0.02
warmup_steps: 200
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
  data_dir: data/lmd-synth3
  config: clips
  clip_frames: 150
  stride_frames: 15
  validation_fraction: 0.1
  music_recipe: beat41
model:
  preset: tiny          # 2.2 M parameters, temporal patches of 3 frames
  init_from: runs/previous/lmd-synth-tiny   # the LMD-Synth 2 model bundled before 2026-12-19 (git history)
  overrides:
    dropout: 0.0
