# udem1, as in Duckietown's map of that name but without its objects (signs, trees):
# an outer loop with an inner road across it, joined by T-junctions.
# Rows top to bottom (the first row is at z = 0). A tile is kind/orientation, the
# orientation being the direction in which a robot drives on it.
tiles:
- [floor, floor, floor, floor, floor, floor, floor, floor]
- [floor, curve_left/W, straight/W, 3way_left/W, straight/W, straight/W, curve_left/N, asphalt]
- [floor, straight/S, grass, straight/N, asphalt, asphalt, straight/N, asphalt]
- [floor, 3way_left/S, straight/W, 3way_left/N, asphalt, asphalt, straight/N, asphalt]
- [floor, straight/S, grass, straight/N, asphalt, curve_right/N, curve_left/E, asphalt]
- [floor, curve_left/S, straight/E, 3way_left/E, straight/E, curve_left/E, asphalt, asphalt]
- [floor, floor, floor, floor, floor, floor, floor, floor]
tile_size: 0.585
