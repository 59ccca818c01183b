# Smallest budget: tests and CI. Short clips, same resolution.
synthesize:
  duration_s: 4.0
