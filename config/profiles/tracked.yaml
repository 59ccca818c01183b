# The full method, as on a real capture: NeuS on the tracked cameras and the estimated semantic maps
# (the default config trains on the synthetic captures' ground-truth cameras and maps, to study reconstruction alone).
neus:
  cameras: tracked
  semantics: masks
masks:
  source: estimated
