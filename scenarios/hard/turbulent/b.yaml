# Hard starts in turbulent water (issue 12, docs/exploration.md): scenarios/hard/b.yaml
# (the paper's flow and source, four starts the paper would not attempt) with the puff
# plume section of scenarios/turbulent/b.yaml (docs/puff.md), realised per trial from
# the trial's seed. Nothing else differs.
name: hard_b_turbulent            # variants hard_b_turbulent-1 .. -4
workspace: {size: [500.0, 250.0], cell: 5.0}   # m, centred on the origin; tracker cell
source: {position: [102.5, -52.5], rate: 100.0}   # m; kg/s into the mixed layer
flow: {velocity: [-1.2247, 1.2247]}                 # m/s, where the water moves to
plume:
  solver: puff
  eddy_diffusivity: 0.5            # m^2/s, what the trackers are told (Bessel); the fv plume's
  molecular_diffusivity: 4.9e-10   # fluorescein
  depth: 1.0
  duration: 720.0                  # s: launch age 90 + arming <= 10 + tracker.max_time 600
  output_interval: 1.0
  puff_rate: 1.0
  initial_radius: 0.72
  growth_rate: 0.1
  relative_diffusivity: 0.05
  meander_speed: 0.18
  meander_length: 25.0
  meander_time: 20.0
  meander_modes: 16
  time_step: 1.0
starts:
  - [152.0, -102.0]   # hard_b_turbulent-1: 70 m upstream of the source, on its axis
  - [173.2, 18.2]   # hard_b_turbulent-2: 100 m crosswind of the source
  - [-240.0, 115.0]   # hard_b_turbulent-3: the far downstream corner (10 m inside)
  - [67.1, -17.1]   # hard_b_turbulent-4: inside the plume, 50 m downstream on its axis
