# real
model.feature_net: release
model.normal_depth: true
data.scans:
  - real-scans/castle-p30
  - "real-scans/entry-p10"
data.interval_scale: 1.06
anchors: &a {x: 1}
ref: *a
block: |
  text
