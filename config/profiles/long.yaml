# Twice the default's NeuS iterations, for a lower Chamfer on this 2-core CPU: a vanilla training takes about
# 11-12 min instead of 5-7 (two at a time). Without hand-object slip, vanilla's object part reaches the <= 1 % target
# (bench/RESULTS.md, "Twice the iterations").
neus:
  iterations: 4000
