# Settings of the mini scenario's runs (512-px navcams): disparities scaled to the smaller images.
terrain:
  stereo: {min_disparity_px: 2, num_disparities_px: 112}
  grid: {half_extent_m: 8.0, max_range_m: 9.0}
