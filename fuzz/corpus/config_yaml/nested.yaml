train:
  lr: 0.001
  milestones: [1, 3, 5, 7]
  mode: unsupervised
loss:
  ssim:
    enabled: false
