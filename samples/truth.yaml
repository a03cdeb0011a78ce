approach_40m:
  position:
  - 1.987616
  - 3.975232
  - 39.75232
  marker_visible: true
final_12m:
  position:
  - -0.599132
  - 0.239653
  - 11.982638
  marker_visible: true
overhead_6m:
  position:
  - 0.0
  - 0.0
  - 6.0
  marker_visible: true
no_marker:
  position:
  - 0.0
  - 0.0
  - 15.0
  marker_visible: false
