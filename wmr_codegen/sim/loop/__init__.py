"""One closed loop: the sample defined once (definition), and the executors that run it."""
