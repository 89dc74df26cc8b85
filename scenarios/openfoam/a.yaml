# Scenario a (../a.yaml) with its plume from OpenFOAM's scalarTransportFoam, run by sourcetrack
# from this file (docs/openfoam.md; needs OpenFOAM: apt-get install openfoam). The same source,
# current, diffusivity and 2.5 m output cells as ../a.yaml, so the fv and OpenFOAM plumes of a
# can be compared cell by cell. Any scenario runs on OpenFOAM with --set plume.solver=openfoam.
name: a_openfoam                   # its own plume cache file and variants a_openfoam-1, -2
workspace: {size: [500.0, 250.0], cell: 5.0}   # m, centred on the origin; tracker cell
source: {position: [2.5, 2.5], rate: 100.0}   # m; kg/s into the mixed layer
flow: {velocity: [1.2247, 1.2247]}                 # m/s, where the water moves to
plume:
  solver: openfoam
  eddy_diffusivity: 0.5              # m^2/s, DT = eddy + molecular (as the fv solver's D)
  molecular_diffusivity: 4.9e-10     # fluorescein
  depth: 1.0                         # m, the one-cell mesh's thickness
  resolution: 2.5                    # m, mesh cell
  convection_scheme: vanLeer         # Gauss vanLeer (TVD)
  time_scheme: Euler
  max_courant: 0.5
  duration: 600.0
  output_interval: 1.0
starts: [[60.0, 60.0], [120.0, 120.0]]
