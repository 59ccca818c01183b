# The original capture schedule (GPU budget): 60 s clips at 1920x1080, sampled at 6 fps.
synthesize:
  width: 1920
  height: 1080
  duration_s: 60.0
