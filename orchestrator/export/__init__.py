"""A recorded run in other tools' formats: tidy tables (Parquet or CSV) and a ROS 2 bag.

``tables`` builds one table per message family of a log, ``table_files`` writes a table
as Parquet or CSV (the sweep's table goes through it too), ``ros_types`` declares the ROS 2
message types of the bag (standard ones and commflock's own, with their ``.msg`` text), and
``rosbag`` writes the bag.
"""
