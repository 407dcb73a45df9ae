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
# per-hop stamps (wall clock), for the latency breakdown: the decoder's, copied from the HandEstimate,
builtin_interfaces/Time decoder_receive_time          # the decoder took the EEG frame holding the window's last sample
builtin_interfaces/Time decoder_inference_start_time  # the window went into the decoder's model
builtin_interfaces/Time decoder_inference_end_time    # the decoder's model returned
builtin_interfaces/Time decoder_publish_time          # the HandEstimate was published
# and the copilot's own:
builtin_interfaces/Time receive_time          # the copilot took the HandEstimate
builtin_interfaces/Time judge_start_time      # every stream the point needs had reached its window's last sample: judging began
builtin_interfaces/Time publish_time          # this verdict was published
uint32 batch_size                             # points judged in one batch with this one
