# Scenario a of the paper (Table I). Calibration notes: see README "Plume calibration".
name: a
workspace: {size: [500.0, 250.0], cell: 5.0}
source: {position: [2.5, 2.5], rate: 2.5}
flow: {velocity: [1.2247, 1.2247]}
plume:
  solver: fv
  eddy_diffusivity: 0.5
  depth: 1.0
  resolution: 2.5
  duration: 600.0
  output_interval: 1.0
starts: [[60.0, 60.0], [120.0, 120.0]]
