# A harbour (docs/harbour.md): a quay along the south, a detached breakwater 70 m off it and a
# groyne from the quay at the west end of the basin between them. The outfall is on the quay at
# the east end of the basin; an ebb tide runs west along the coast (M2 ellipse, 0.5 m/s) and the
# potential flow deflects it around the breakwater and the groyne, through the basin and out of
# its west gap. The boat starts in the basin. Everything else is scenario a's (the calibrated
# plume, the paper's boat, sonde and tracker).
name: harbour
workspace:
  size: [400.0, 250.0]      # m, x in [-200, 200], y in [-125, 125]
  cell: 5.0
  land:                     # polygons in local metres, each ring closed
    - [[-200.0, -125.0], [200.0, -125.0], [200.0, -75.0], [-200.0, -75.0], [-200.0, -125.0]]  # quay
    - [[-100.0, -5.0], [80.0, -5.0], [80.0, 5.0], [-100.0, 5.0], [-100.0, -5.0]]  # breakwater
    - [[-130.0, -75.0], [-120.0, -75.0], [-120.0, -40.0], [-130.0, -40.0], [-130.0, -75.0]]  # groyne
source: {position: [42.5, -72.5], rate: 100.0}   # the outfall, on the quay's edge
flow:
  tidal: {major_m_s: 0.5, minor_m_s: 0.05, orientation_deg: 180.0, period_s: 44712.0,
          phase_deg: 0.0}     # ebb: westward at t = 0, turning slowly (12.42 h period)
  around_land: potential
plume:
  solver: fv
  eddy_diffusivity: 0.5
  molecular_diffusivity: 4.9e-10
  depth: 1.0
  resolution: 2.5
  duration: 600.0
  output_interval: 1.0
starts:
  - [-60.0, -40.0]          # mid-basin, downstream of the outfall
  - [-105.0, -20.0]         # the west gap, behind the groyne
  - [10.0, -25.0]           # under the breakwater, crosswind of the outfall
