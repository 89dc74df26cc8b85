# Scenario b with the paper's own plume: its 600 OpenFOAM frames, imported onto the 5 m grid.
# Needs ../shared (the frames are not part of this repository). Source and flow as in ../b.yaml.
name: b_paper                      # its own plume cache file and variants b_paper-1, -2
workspace: {size: [500.0, 250.0], cell: 5.0}   # m, centred on the origin; tracker cell
source: {position: [102.5, -52.5], rate: 100.0}   # m; kg/s into the mixed layer
flow: {velocity: [-1.2247, 1.2247]}                 # m/s, where the water moves to
plume:
  solver: frames                     # the paper's own OpenFOAM frames (ParaView CSV)
  frames: ../../../shared/reference/paper-openfoam/b.tar.xz
  duration: 599.0                    # output_0 ... output_599
  output_interval: 1.0
starts: [[0.0, 50.0], [-120.0, 120.0]]
