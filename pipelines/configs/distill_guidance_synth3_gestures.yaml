# Fast student of the real-dancer model after its keyword-line fine-tune
# (configs/lmd_synth3_tiny_gestures.yaml, bundled as pipelines/pretrained/lmd-synth3-tiny):
# guidance distillation, DDIM 4 steps, started from the student of the model before that
# fine-tune (distill.student_init) instead of a copy of the teacher, 45 minutes.
# OMP_NUM_THREADS=1 justlmd train --config distill_guidance_synth3_gestures   (resume: add resume=latest)
mode: distill
output_dir: runs/distill-guidance-synth3-gestures-student
seed: 0
max_steps: 1500
time_limit_minutes: 45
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
  student_init: pipelines/pretrained/lmd-synth3-tiny-fast   # the student of the earlier teacher
  method: guidance
  guidance_scale: 2.0
  lyrics_guidance_scale: 1.0
  num_inference_steps: 4
  eta: 0.5             # as the earlier students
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
