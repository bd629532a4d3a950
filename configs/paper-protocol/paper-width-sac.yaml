# The SAC baseline in the paper's data regime with the paper's own learner size.
base: sac.yaml
name: pp-sac-wide
agent:
  hidden: [256, 256]
  batch_size: 512
