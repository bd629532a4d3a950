# The guided generalist (generalist-guided.yaml) with the paper's proximity penalties,
# the guide flying the static scenes only, and the policy's actor pulled toward the
# guide's actions on its flights (agent.imitation, ours, unfiltered). The paper's
# penalties keep the fast movers; the imitation term opens corridors that the same
# penalties keep closed without it (docs/generalisation.md, "Imitating the guide").
# Trained from the default's learner: --init-from a run of fast.yaml.
base: generalist-guided.yaml
name: generalist-imitation
env:
  params:
    near_penalty: 25.0
    warn_penalty: 10.0
agent:
  imitation: 0.4
  imitation_filter: false
train:
  guide_movers: false
