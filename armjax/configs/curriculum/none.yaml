# No curriculum: every episode is drawn from the env config's task
threshold: 0.9
window: 10
min_iterations: 10
stages: []
