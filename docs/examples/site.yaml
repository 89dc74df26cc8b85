# An example site (docs/site.md): a coast and a quay from GeoJSON, a tidal current from a
# CF-netCDF file, both in lon/lat about the workspace centre. Make the two files first:
#   python docs/examples/make_site_files.py      (writes them beside this file)
name: example_site
workspace:
  size: [400.0, 200.0]
  cell: 5.0
  land: {geojson: coast.geojson, crs: "EPSG:4326", origin: [4.28, 51.95]}
source: {position: [-7.5, -40.0], rate: 5.0}   # an outfall on the quay's east side
flow: {file: currents.nc, crs: "EPSG:4326", origin: [4.28, 51.95]}
plume: {duration: 600.0, resolution: 2.5}
starts: [[120.0, 40.0], [-120.0, 60.0]]
