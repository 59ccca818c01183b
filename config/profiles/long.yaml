# Twice the default's NeuS iterations, for a lower Chamfer on this 2-core CPU: a training takes 10.8-12.5 min
# (vanilla) and 16.5-17.3 min (ours) instead of 5.0-6.6 and 7.8-10.2 (two one-thread trainings at a time).
# Without hand-object slip, vanilla's object part reaches the <= 1 % target (docs/results/neus.md, "Twice the iterations").
neus:
  iterations: 4000
