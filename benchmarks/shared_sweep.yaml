# A small sweep over the reference repository's meshes with the bundled encoder (issue 5's table):
#   mideform sweep benchmarks/shared_sweep.yaml --out out/shared_sweep --eval-encoder bundled
# Paths are relative to this file: ../../shared/meshes is the CI machine's copy.
- {mesh: ../../shared/meshes/vase1.obj, prompt: a tall twisted cylinder, base_prompt: a cylinder, options: {preset: demo, iters: 100}}
- {mesh: ../../shared/meshes/vase1.obj, prompt: a tall twisted cylinder, base_prompt: a cylinder, options: {preset: demo, iters: 100, param: vertices}}
- {mesh: ../../shared/meshes/vase1.obj, prompt: a tall twisted cylinder, base_prompt: a cylinder, options: {preset: demo, iters: 100, vc: false}}
- {mesh: ../../shared/meshes/chair1.obj, prompt: a tall box, base_prompt: a box, options: {preset: demo, iters: 100}}
- {mesh: ../../shared/meshes/chair1.obj, prompt: a tall box, base_prompt: a box, options: {preset: demo, iters: 100, param: vertices}}
- {mesh: ../../shared/meshes/chair1.obj, prompt: a tall box, base_prompt: a box, options: {preset: demo, iters: 100, vc: false}}
