# Waiting-time status of every configured series (topic `waits`).
std_msgs/Header header    # stamp: sim time of the newest epoch; frame_id: earth
WaitStatus[] entries      # criteria x thresholds x windows (windows that have a value only)
