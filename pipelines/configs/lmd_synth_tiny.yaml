# The bundled default model: the tiny denoiser trained on LMD-Synth (synthetic) on 2 CPU cores.
# justlmd synth --out data/lmd-synth --hours 1 --seed 0
# OMP_NUM_THREADS=1 justlmd train --config lmd_synth_tiny   (about 55 min on one core of a 2-core machine)
output_dir: runs/lmd-synth-tiny
seed: 0
max_steps: 3600
time_limit_minutes: 56
batch_size: 32
learning_rate: 4.0e-4
weight_decay: 0.02
warmup_steps: 300
ema_decay: 0.999
drop_music_prob: 0.2
drop_lyrics_prob: 0.3
log_every: 50
val_every: 1000
checkpoint_every: 1000
sample_steps: 20
data:
  data_dir: data/lmd-synth
  config: clips
  clip_frames: 150
  stride_frames: 15
  validation_fraction: 0.1
model:
  preset: tiny          # 2.2 M parameters, temporal patches of 3 frames
  overrides:
    dropout: 0.0        # a short CPU run underfits; dropout's random masks cost ~25 % of a step
