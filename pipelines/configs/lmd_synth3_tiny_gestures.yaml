# Issue 22: the real-dancer model acts out only the held gestures (point, wave, left, ...) and
# misses the moving ones (clap, shake, jump, step, turn), even on its training songs. 55 more
# minutes from the bundled real-dancer model (pipelines/pretrained/lmd-synth3-tiny) on the same
# data, with the loss on keyword-line frames weighted 8x (27 % of the frames are keyword-line frames).
# Chosen on the 17 validation songs of LMD-Synth 3 (82 keyword lines, bench-style gesture accuracy):
# the bundled model 50.0 %, this recipe with weight 4 51.2 %, with weight 8 56.1 %.
# OMP_NUM_THREADS=1 justlmd train --config lmd_synth3_tiny_gestures   (resume: add resume=latest)
output_dir: runs/lmd-synth3-tiny-gestures8
seed: 1
max_steps: 3000
time_limit_minutes: 55
batch_size: 32
learning_rate: 2.0e-4
weight_decay: 0.02
warmup_steps: 100
ema_decay: 0.999
drop_music_prob: 0.2
drop_lyrics_prob: 0.3
timestep_weighting: min_snr   # min(SNR_t, 5), as the bundled model's second stage
min_snr_gamma: 5.0
keyword_frame_weight: 8.0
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
  init_from: pipelines/pretrained/lmd-synth3-tiny   # the bundled two-stage min-SNR model
  overrides:
    dropout: 0.0
