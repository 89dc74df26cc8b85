# Scenario a of the paper (Table I): source, wave velocity and two USV starts (variants a-1, a-2).
#
# Plume calibration (README, "Plume calibration"; once, from the paper's own OpenFOAM frames,
# the same for a, b and c):
# - source.rate: the paper states 2.5 kg/s, but its frames gain 100.0 kg/s of tracer into a
#   one-cell (1 m) thick mesh, all in the 5 m source cell (measured mass budget, all three
#   scenarios). 100 = 40 x 2.5; the OpenFOAM case is not public, so the cause of the factor is
#   unknown. We inject what the paper's plume actually carried: 100 kg/s into a 1 m layer.
# - plume.eddy_diffusivity: 0.5 m^2/s, the best mean IoU of the >= 0.1 cells at t = 300 s over
#   scenarios a and b (scan 0..2 m^2/s; 0.45 and 0.6 are within 0.01). It stands in for the numerical
#   diffusion of the paper's 5 m OpenFOAM grid; the stated 4.9e-10 m^2/s alone gives IoU 0.26.
name: a
workspace: {size: [500.0, 250.0], cell: 5.0}   # m, centred on the origin; tracker cell
source: {position: [2.5, 2.5], rate: 100.0}   # m; kg/s into the mixed layer
flow: {velocity: [1.2247, 1.2247]}                 # m/s, where the water moves to
plume:
  solver: fv
  eddy_diffusivity: 0.5
  molecular_diffusivity: 4.9e-10     # fluorescein
  depth: 1.0
  resolution: 2.5
  duration: 600.0
  output_interval: 1.0
starts: [[60.0, 60.0], [120.0, 120.0]]
