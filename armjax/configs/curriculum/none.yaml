# No curriculum: every episode is drawn from the env config's task
stages: []
