# Upper bound: rank 1 = true position + N(0, noise^2), lower ranks near misses -> OracleVPR
kind: oracle
noise: 1.0                 # m
spread: 3.0                # m, lower ranks around the truth
k: 25
