# One step of the task (docs/loop.md), published on the global /step topic by the step's
# clock master: the simulated world (lockstep or real time) or, on robots, a step clock.
# Every robot's nodes run the same sequence from it:
#   turn (from header.stamp) -> sense (at `sense`) -> identify window (sense .. identify_end)
#   -> exchange window (identify_end .. exchange_end) -> integrate -> decide.

# Stamp: the step's start t_k; the turntable starts its turn then.
std_msgs/Header header
# Episode counter of the run, from 0.
uint32 episode
# Step within the episode; 0 is the episode's start (no turn, the world placed everything).
uint32 step
# The turn is over: the camera frame and the joint state of this step are taken at this time.
builtin_interfaces/Time sense
# End of the identify window: from `sense` the LEDs play each robot's first frame of the
# step (its angle and landmarks); receivers learn who they see.
builtin_interfaces/Time identify_end
# End of the exchange window: from `identify_end` the LEDs play the frame that adds the
# robots identified in the identify window; the observation uses what is decoded here.
builtin_interfaces/Time exchange_end
# LED line-code base period of the run, microseconds.
uint32 base_period_us
# Communication mode of the run: event-vlc, radio, none or radio-id.
string mode
