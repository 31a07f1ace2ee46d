# One cluster of the tick's LiDAR frame (world frame W).

float64[3] center             # m
float64[3] box_min            # the axis-aligned box round its points, m
float64[3] box_max
uint32 n_points
