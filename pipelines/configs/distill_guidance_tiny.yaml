# The bundled fast student (pipelines/pretrained/lmd-synth-tiny-fast): guidance distillation,
# DDIM 4 steps; see
# pipelines/distillation.py. Same data as the teacher (configs/lmd_synth2_tiny.yaml):
# bash scripts/fetch_music.sh
# justlmd synth --out data/lmd-synth2 --hours 1 --music data/music/train --seed 2
# OMP_NUM_THREADS=1 justlmd train --config distill_guidance_tiny   (resume: add resume=latest)
# (55 min on one core of a 2-core machine: 1928 steps; the consistency run beside it:
# configs/distill_lcm_tiny.yaml, same budget, 1623 steps)
mode: distill
output_dir: runs/distill-guidance-tiny
seed: 0
max_steps: 4000
time_limit_minutes: 55
batch_size: 32
learning_rate: 1.0e-4
weight_decay: 0.0
warmup_steps: 100
ema_decay: 0.999
drop_music_prob: 0.1
drop_lyrics_prob: 0.3
log_every: 25
val_every: 250
val_batches: 4
checkpoint_every: 250
keep_checkpoints: 2
early_stopping_patience: 0
distill:
  teacher: pipelines/pretrained/lmd-synth-tiny
  method: guidance
  guidance_scale: 2.0
  lyrics_guidance_scale: 1.0
  num_inference_steps: 4
  eta: 0.5             # chosen on a fresh tuning set (seed 103): FID_k 31.8 vs 34.6 at eta 1
  original_steps: 50
  target_ema_decay: 0.95  # unused by this method
data:
  data_dir: data/lmd-synth2
  config: clips
  clip_frames: 150
  stride_frames: 15
  validation_fraction: 0.1
model:
  preset: tiny   # ignored in distill mode: the student copies the teacher
