# One tracked box of the tick's colour image.

int64 track_id                # the ByteTrack id
float64[4] xyxy               # pixels: left, top, right, bottom
string label                  # the detector's class label
float64 score                 # the detector's confidence, 0..1
uint32 mask_px                # pixels of its depth mask
