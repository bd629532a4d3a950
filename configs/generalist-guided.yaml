# The carrot generalist (generalist-carrot.yaml) with guided flights (ours): over the
# first 500k env steps a share of the environments, falling from half to none, fly
# the plan follower, and their flights go in the replay like the policy's
# (train.guide). The proximity penalties are a tenth of the paper's, so that a
# corridor flown to the goal pays more than a crash. Trained from the default's
# learner (--init-from a run of fast.yaml), it passes corridors that the same
# learner trained unguided never passed (docs/generalisation.md, "Guided flights").
base: generalist-carrot.yaml
name: generalist-guided
env:
  params:
    near_penalty: 2.5
    warn_penalty: 1.0
train:
  guide: 0.5
  guide_steps: 500000
