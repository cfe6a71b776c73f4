# Settings of the mini scenario's runs (512-px navcams): disparities scaled to the smaller images.
terrain:
  # the occlusion-edge band in pixels: 3 px at 2048 px wide is under 1 px here
  stereo: {min_disparity_px: 2, num_disparities_px: 112, edge_window_px: 1}
  grid: {half_extent_m: 8.0, max_range_m: 9.0}
