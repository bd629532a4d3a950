# The proposed model in the paper's data regime with the paper's own learner size:
# 2 x 256 and batches of 512 (SPEC 6). About 8 times slower per update than 2 x 64
# on a 2-core CPU (docs/paper-protocol.md).
base: ours.yaml
name: pp-ours-wide
agent:
  hidden: [256, 256]
  batch_size: 512
