# Something the operator or the tool did: start/stop, e-stop, marks, ground-truth grid points, floors.
std_msgs/Header header            # frame_id = map
string kind                       # start | stop | estop | estop_release | mark | grid_point | floor | source | fault
string label                      # free text (mark note, grid point id, fault text; floor: the floor number)
float64 x                         # metres in map (NaN when not applicable)
float64 y
string data                       # JSON with extra fields (grid spacing, scan count, floor: {"floor": F, "building": B|null}, ...); "" if none
