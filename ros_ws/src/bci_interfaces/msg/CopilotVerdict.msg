# The copilot's second thought about one decoded point.

uint8 SEARCHING = 0                         # LED on to first digit touch: reaction, then the reach
uint8 LIFTING = 1                           # grasping and lifting (first touch to lift-off done)
uint8 HOLDING = 2                           # holding the object in the air
uint8 PUTTING = 3                           # replacing the object on the table and releasing it
uint8 RETURNING = 4                         # released to the next LED on: the return, then rest
uint8 UNRELY = 5                            # virtual state: the classifier disagrees with the machine

std_msgs/Header header                      # stamp: as the HandEstimate's (the time the point refers to)
uint8 state                                 # the state machine's state (SEARCHING..RETURNING)
string state_name                           # its name
uint8 classifier_state                      # the label model's most probable state (SEARCHING..RETURNING)
float32[] state_probabilities               # label model's probabilities, one per state SEARCHING..RETURNING; empty for an unjudged point
bool unrely                                 # true when classifier_state differs from state
float32 confidence                          # critic's confidence that the point is right, 0..1; NaN for a point that could not be judged (no matching window)
float32 threshold                           # threshold applied: the state's, or max(the state's, UNRELY's) when unrely
bool accepted                               # confidence >= threshold: the point is passed on /copilot/target
geometry_msgs/Point midpoint                # m, the decoded midpoint being judged
uint64 window_last_sample                   # EEG sample index of the decoded window's last sample
builtin_interfaces/Time source_wall_time    # wall-clock time at which the source published the window's last sample
float32 latency_s                           # s, wall-clock from source_wall_time to the publication of this verdict
