"""What the robot measures: sensor suites (suite) and the loop's sensor stage (stage)."""
