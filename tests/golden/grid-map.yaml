image: map.pgm
mode: trinary
resolution: 0.1
origin: [500097.7, 4200197.7, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.1
