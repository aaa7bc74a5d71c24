"""Flight data: rosbag2 recording (MCAP or sqlite3, split, crash-safe), salvage, timed replay,
replay through the controller core, and plots of any bag of the suite."""
