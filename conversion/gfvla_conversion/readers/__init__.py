"""Raw recordings -> `SourceEpisode`: demonstration folders (frames, state, perception), ROS 2 bags through a
topic map, alignment onto a constant-fps grid, and the time base relating dataset frames to source frames."""
