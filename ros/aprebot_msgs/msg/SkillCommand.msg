# A request to run one evasive skill now.

string name                   # the skill: hop, crouch, jump, backoff or dash
float64 direction             # hop: +1 left, -1 right; ignored by the others
float64 intensity             # 0..1
