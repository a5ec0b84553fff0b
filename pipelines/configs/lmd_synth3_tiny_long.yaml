# Second stage on LMD-Synth 3 (uniform timestep weighting, as EDGE):
# 82 more minutes from the 38-minute fine-tune of configs/lmd_synth3_tiny.yaml, learning rate restarted.
# OMP_NUM_THREADS=1 justlmd train --config lmd_synth3_tiny_long   (resume: add resume=latest)
output_dir: runs/lmd-synth3-tiny-long
seed: 0
max_steps: 6000
time_limit_minutes: 82
batch_size: 32
learning_rate: 4.0e-4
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
early_stopping_patience: 0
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
  init_from: runs/lmd-synth3-tiny/pipeline   # the 38-min LMD-Synth 3 fine-tune (configs/lmd_synth3_tiny.yaml)
  overrides:
    dropout: 0.0
