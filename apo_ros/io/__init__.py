"""Files and bags: safe YAML, atomic writes, gains files, rosbag2/MCAP bags, JointState CDR."""
