# Fast student of the real-dancer model with its own sampler defaults folded in, the guidance interval too:
# at the noise levels of the teacher's first 20 % of steps (t > ~800) the target is its unguided (g 1)
# prediction, below them guidance 3 / lyrics guidance 0, as the teacher samples; DDIM 4 steps.
# Measured (stop 34) farther from the held-out dancers than distill_guidance_synth3_g3: not bundled.
# Same data as the teacher:
# justlmd synth --out data/lmd-synth3 --hours 1 --music data/music/train --aistpp ../shared/aistpp \
#   --seed 3 --keyword-rate 0.3
# OMP_NUM_THREADS=1 justlmd train --config distill_guidance_synth3_gi   (resume: add resume=latest)
mode: distill
output_dir: runs/distill-guidance-synth3-gi
seed: 0
max_steps: 2400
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
  teacher: pipelines/pretrained/lmd-synth3-tiny
  method: guidance
  # guidance weights left out: the teacher's own (3 / 0); its interval named (the teacher's own 0.2-1)
  guidance_start: 0.2
  num_inference_steps: 4
  eta: 0.5             # as the LMD-Synth 2 student (chosen there on a separate tuning set)
  original_steps: 50
  target_ema_decay: 0.95  # unused by this method
data:
  data_dir: data/lmd-synth3
  config: clips
  clip_frames: 150
  stride_frames: 15
  validation_fraction: 0.1
  music_recipe: beat41
model:
  preset: tiny   # ignored in distill mode: the student copies the teacher
