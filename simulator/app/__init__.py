"""The application layer: the ``collector-sim`` console script, ``compare`` sweeps and reports, DQN
training and evaluation commands, and the HTTP client for remote planners. It may import every
package (simulator core, planners, service); nothing below it imports it."""
