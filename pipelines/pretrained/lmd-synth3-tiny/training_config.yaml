mode: train
output_dir: runs/lmd-synth3-tiny-minsnr
seed: 0
max_steps: 6000
batch_size: 32
gradient_accumulation_steps: 1
learning_rate: 0.0004
weight_decay: 0.02
warmup_steps: 200
max_grad_norm: 1.0
mixed_precision: 'no'
ema_decay: 0.999
ema_warmup: true
drop_music_prob: 0.2
drop_lyrics_prob: 0.3
timestep_weighting: min_snr
min_snr_gamma: 5.0
loss_weights:
  simple: 0.636
  velocity: 2.964
  fk: 0.646
  foot_skate: 10.942
log_every: 50
val_every: 500
val_batches: 8
sample_every: 0
sample_windows: 8
sample_steps: 20
checkpoint_every: 500
keep_checkpoints: 3
resume: null
time_limit_minutes: 82
early_stopping_patience: 0
early_stopping_min_delta: 0.005
num_workers_threads: null
data:
  data_dir: data/lmd-synth3
  config: clips
  clip_frames: 150
  stride_frames: 15
  validation_fraction: 0.1
  cache_dir: null
  music_recipe: beat41
model:
  preset: tiny
  overrides:
    dropout: 0.0
  init_from: runs/lmd-synth3-tiny/pipeline
distill:
  teacher: pipelines/pretrained/lmd-synth-tiny
  method: consistency
  guidance_scale: 2.0
  lyrics_guidance_scale: 1.0
  num_inference_steps: 4
  eta: null
  original_steps: 50
  target_ema_decay: 0.95
export_dir: null
