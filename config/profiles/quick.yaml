# Smallest budget: tests and CI. Short clips, same resolution.
synthesize:
  duration_s: 4.0
neus:
  iterations: 300       # enough for the semantic head to label the object (100 was not)
  batch_rays: 128
  n_samples: 16
  n_importance: 16
  up_sample_steps: 1
  render_scale: 0.1
  mesh_resolution: 64
  pose_polish: 0        # the default's 4 rounds render 4 x 512 rays of each of the 22 trained frames, with 4 backward
                        # passes a round, against the 300 x 128 rays of a quick training
