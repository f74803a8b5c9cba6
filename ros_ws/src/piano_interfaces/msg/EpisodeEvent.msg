# Start and end of an episode (published by the sim).
uint8 START=0
uint8 END=1
std_msgs/Header header
uint8 event
uint32 episode
uint32 step               # START: 0; END: the number of steps taken
uint32 num_steps          # length of the trajectory in frames (END; START: 0)
int64 seed
string piece              # the piece the score's goals name (END; START: empty, as the sim
                          # learns it, and num_steps, from the episode's first goal)
bool terminated           # END: ended early (e.g. wrong_press_termination)
string reason
