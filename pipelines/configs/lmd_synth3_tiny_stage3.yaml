# Third stage on LMD-Synth 3 (min-SNR-5): 95 more minutes from the bundled two-stage model
# (pipelines/pretrained/lmd-synth3-tiny), learning rate restarted at 3e-4.
# Measured (benchmarks/results/human_stage3.json): it over-fitted (FID_k 80.2, beat lock lost); not bundled.
# OMP_NUM_THREADS=1 justlmd train --config lmd_synth3_tiny_stage3   (resume: add resume=latest)
output_dir: runs/lmd-synth3-tiny-stage3
seed: 0
max_steps: 9000
time_limit_minutes: 95
batch_size: 32
learning_rate: 3.0e-4
weight_decay: 0.02
warmup_steps: 200
ema_decay: 0.999
drop_music_prob: 0.2
drop_lyrics_prob: 0.3
timestep_weighting: min_snr   # min(SNR_t, 5): less gradient on the noisiest steps
min_snr_gamma: 5.0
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
