# One decoded hand position: index finger and thumb tips, and their midpoint.

std_msgs/Header header                      # stamp: time the estimate refers to = time of the window's last sample + delay_s; frame_id: way_eeg_gal
geometry_msgs/Point index                   # m, index fingertip (dataset sensor 2) in frame_id
geometry_msgs/Point thumb                   # m, thumb tip (dataset sensor 3) in frame_id
geometry_msgs/Point midpoint                # m, midpoint of index and thumb
uint64 window_first_sample                  # EEG sample index (500 Hz, since the stream began) of the window's first sample
uint64 window_last_sample                   # EEG sample index of the window's last sample
float32 delay_s                             # s, how far after the window's last sample the estimate refers to
builtin_interfaces/Time source_wall_time    # wall-clock time at which the source published the window's last sample
float32 latency_s                           # s, wall-clock from source_wall_time to the publication of this estimate
string model_id                             # identifier of the checkpoint that produced it
bool uses_emg                               # true when the model fused EMG with EEG
# per-hop stamps (wall clock, the decoder's host), for the latency breakdown:
builtin_interfaces/Time receive_time          # the decoder took the EEG frame holding the window's last sample
builtin_interfaces/Time inference_start_time  # the batch holding this window went into the model
builtin_interfaces/Time inference_end_time    # the model returned
builtin_interfaces/Time publish_time          # this estimate was published
uint32 batch_size                             # windows in the inference batch (more than 1 when the decoder had fallen behind)
