"""Layer 1, what attacks and methods see of a policy: the threat model, policy inputs, action
distributions, victims (SB3, recurrent, dueling), hand-written backprop and projected ascent."""
