# loop_empty, as in Duckietown's map of that name: one loop of road on a floor.
# Rows top to bottom (the first row is at z = 0). A tile is kind/orientation, the
# orientation being the direction in which a robot drives on it.
tiles:
- [floor, floor, floor, floor, floor, floor, floor, floor]
- [floor, curve_left/W, straight/W, straight/W, straight/W, straight/W, curve_left/N, floor]
- [floor, straight/S, floor, floor, floor, floor, straight/N, floor]
- [floor, straight/S, floor, floor, floor, floor, straight/N, floor]
- [floor, straight/S, floor, floor, curve_right/N, straight/E, curve_left/E, floor]
- [floor, curve_left/S, straight/E, straight/E, curve_left/E, floor, floor, floor]
- [floor, floor, floor, floor, floor, floor, floor, floor]
tile_size: 0.585
