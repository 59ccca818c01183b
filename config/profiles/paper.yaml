# The original capture schedule (GPU budget): 60 s clips at 1920x1080, sampled at 6 fps.
synthesize:
  width: 1920
  height: 1080
  duration_s: 60.0
neus:
  backend: mlp
  iterations: 100000
  batch_rays: 1024
  n_samples: 64
  n_importance: 64
  up_sample_steps: 4
  lr: 5.0e-4
  checkpoint_every: 5000
  mesh_resolution: 512
  skip_weight: 0.0        # every sample rendered with gradients, eikonal on all samples: plain NeuS
  eikonal_fraction: 1.0
