# Capacity (issue 22: is the 2.2 M-parameter tiny denoiser what holds the real-dancer model back?):
# the bundled real-dancer model grown from 4 to 6 decoder layers (two new layers that start as the
# identity, model.init_layers), then trained exactly as lmd_synth3_tiny_more (the same data, steps,
# learning rate and min-SNR weighting), so the two runs differ only in depth.
# justlmd synth --out data/lmd-synth3b --hours 2 --music data/music/train --aistpp ../shared/aistpp --seed 4 --keyword-rate 0.3
# python scripts/mix_lmd_synth.py --main data/lmd-synth3 --add data/lmd-synth3b --out data/lmd-mix33
# OMP_NUM_THREADS=1 justlmd train --config lmd_synth3_tiny_deep6   (resume: add resume=latest)
output_dir: runs/lmd-synth3-tiny-deep6
seed: 0
max_steps: 5000
time_limit_minutes: 110
batch_size: 32
learning_rate: 2.0e-4
weight_decay: 0.02
warmup_steps: 100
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
  data_dir: data/lmd-mix33
  config: clips
  clip_frames: 150
  stride_frames: 15
  validation_fraction: 0.1
  music_recipe: beat41
model:
  preset: tiny          # d 128, temporal patches of 3 frames; 6 decoder layers instead of 4
  init_from: pipelines/pretrained/lmd-synth3-tiny   # the bundled two-stage min-SNR model
  init_layers: [0, 1, -1, 2, 3, -1]                 # -1: a new layer, the identity at the start
  overrides:
    dropout: 0.0
    num_layers: 6
