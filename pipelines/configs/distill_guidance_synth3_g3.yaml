# Fast student of the real-dancer model with its own guidance weights folded in (guidance 3, lyrics guidance 0)
# at every noise level (the teacher's unguided first 20 % of the steps not honoured: distill_guidance_synth3_gi
# honours them and did worse); DDIM 4 steps. The bundled lmd-synth3-tiny-fast.
# Same data as the teacher:
# justlmd synth --out data/lmd-synth3 --hours 1 --music data/music/train --aistpp ../shared/aistpp \
#   --seed 3 --keyword-rate 0.3
# OMP_NUM_THREADS=1 justlmd train --config distill_guidance_synth3_g3   (resume: add resume=latest)
mode: distill
output_dir: runs/distill-guidance-synth3-g3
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
  guidance_scale: 3.0
  lyrics_guidance_scale: 0.0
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
