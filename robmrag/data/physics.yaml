# Physical properties of the movable parts, per category and part semantic: what a person feels
# at the part's handle (its far edge from the hinge, for a hinged part). Each instance draws its own
# values uniformly from these ranges (robmrag/assets/physics.py) and writes them into its files:
# the joint's <dynamics friction damping> in mobility.urdf (joint units: N or N*m) and the part's
# mass in meta.json. Real PartNet-Mobility folders without them get the middle of the range.
#
#   mass_kg:          mass of the moving part at scale 1 (it scales with scale^3 in an episode);
#   friction_n:       Coulomb resistance at the handle, N (hinge or slide friction, seals, latches
#                     and detents lumped together); a part held still by its joint stays put
#                     under loads below it (a laptop lid stays where it is left; a box lid does not);
#   damping_ns_per_m: viscous drag at the handle, N per m/s.
#
# The ranges are order-of-magnitude estimates of household objects, fixed from their physics before
# any method was run on them: drawers on wooden or ball-bearing slides need 3-15 N, a refrigerator's
# magnetic gasket 15-30 N to break, a laptop hinge holds the lid against its weight (m g / 2 at the
# edge, 1.5-4 N), a push button's spring 0.5-3 N. Gravity acts on every part on top of this.
default: {mass_kg: [0.2, 1.0], friction_n: [1.0, 4.0], damping_ns_per_m: [1.0, 4.0]}
parts:
  Safe/door:               {mass_kg: [5.0, 15.0], friction_n: [3.0, 10.0]}
  Door/door:               {mass_kg: [15.0, 30.0], friction_n: [2.0, 6.0], damping_ns_per_m: [2.0, 8.0]}
  Display/screen:          {mass_kg: [2.0, 5.0], friction_n: [10.0, 25.0]}
  Refrigerator/door:       {mass_kg: [4.0, 10.0], friction_n: [15.0, 30.0]}
  Laptop/lid:              {mass_kg: [0.3, 0.8], friction_n: [3.0, 8.0]}
  Lighter/lid:             {mass_kg: [0.01, 0.03], friction_n: [0.5, 2.0], damping_ns_per_m: [0.1, 0.5]}
  Microwave/door:          {mass_kg: [1.0, 3.0], friction_n: [5.0, 15.0]}
  Mouse/button:            {mass_kg: [0.003, 0.008], friction_n: [0.5, 1.0], damping_ns_per_m: [0.05, 0.2]}
  Mouse/wheel:             {mass_kg: [0.003, 0.008], friction_n: [0.2, 0.5], damping_ns_per_m: [0.05, 0.2]}
  Box/lid:                 {mass_kg: [0.5, 3.0], friction_n: [0.5, 2.0]}
  TrashCan/lid:            {mass_kg: [0.2, 1.0], friction_n: [0.5, 2.0]}
  TrashCan/door:           {mass_kg: [1.0, 3.0], friction_n: [1.0, 3.0]}
  KitchenPot/lid:          {mass_kg: [0.4, 1.5], friction_n: [0.2, 1.0]}
  Suitcase/lid:            {mass_kg: [1.0, 3.0], friction_n: [1.0, 4.0]}
  Suitcase/handle:         {mass_kg: [0.3, 0.6], friction_n: [5.0, 15.0]}
  Pliers/leg:              {mass_kg: [0.08, 0.2], friction_n: [1.0, 4.0], damping_ns_per_m: [0.2, 1.0]}
  StorageFurniture/drawer: {mass_kg: [2.0, 8.0], friction_n: [3.0, 15.0]}
  StorageFurniture/door:   {mass_kg: [2.0, 6.0], friction_n: [1.0, 4.0]}
  Remote/button:           {mass_kg: [0.001, 0.003], friction_n: [1.0, 3.0], damping_ns_per_m: [0.05, 0.2]}
  Bottle/cap:              {mass_kg: [0.005, 0.02], friction_n: [3.0, 10.0], damping_ns_per_m: [0.1, 0.5]}
  FoldingChair/seat:       {mass_kg: [1.0, 3.0], friction_n: [2.0, 6.0]}
  Toaster/slider:          {mass_kg: [0.03, 0.08], friction_n: [1.0, 4.0], damping_ns_per_m: [0.2, 1.0]}
  Toaster/knob:            {mass_kg: [0.01, 0.03], friction_n: [0.5, 2.0], damping_ns_per_m: [0.1, 0.5]}
  Lamp/arm:                {mass_kg: [0.3, 1.0], friction_n: [3.0, 10.0]}
  Lamp/head:               {mass_kg: [0.2, 0.5], friction_n: [1.0, 4.0]}
  Dispenser/pump:          {mass_kg: [0.01, 0.03], friction_n: [0.5, 2.0], damping_ns_per_m: [0.1, 0.5]}
  Dispenser/lid:           {mass_kg: [0.005, 0.02], friction_n: [1.0, 3.0], damping_ns_per_m: [0.1, 0.5]}
  Toilet/seat:             {mass_kg: [0.8, 1.5], friction_n: [0.3, 1.5]}
  Toilet/lid:              {mass_kg: [0.5, 1.2], friction_n: [0.3, 1.5]}
  Scissors/blade:          {mass_kg: [0.03, 0.1], friction_n: [0.5, 2.0], damping_ns_per_m: [0.1, 0.5]}
  Table/drawer:            {mass_kg: [1.0, 5.0], friction_n: [3.0, 10.0]}
  Table/door:              {mass_kg: [1.0, 4.0], friction_n: [1.0, 4.0]}
  Printer/lid:             {mass_kg: [0.5, 1.5], friction_n: [1.0, 4.0]}
  Printer/tray:            {mass_kg: [0.2, 0.5], friction_n: [2.0, 6.0]}
  Kettle/lid:              {mass_kg: [0.05, 0.15], friction_n: [2.0, 5.0], damping_ns_per_m: [0.2, 1.0]}
  USB/cap:                 {mass_kg: [0.002, 0.005], friction_n: [2.0, 6.0], damping_ns_per_m: [0.05, 0.2]}
  WashingMachine/door:     {mass_kg: [2.0, 5.0], friction_n: [10.0, 25.0]}
  Oven/door:               {mass_kg: [4.0, 10.0], friction_n: [5.0, 15.0]}
  Faucet/lever:            {mass_kg: [0.05, 0.2], friction_n: [1.0, 4.0], damping_ns_per_m: [0.2, 1.0]}
  Faucet/spout:            {mass_kg: [0.2, 0.5], friction_n: [2.0, 6.0]}
  Phone/lid:               {mass_kg: [0.02, 0.05], friction_n: [1.0, 3.0], damping_ns_per_m: [0.1, 0.5]}
  Phone/button:            {mass_kg: [0.001, 0.003], friction_n: [1.0, 2.0], damping_ns_per_m: [0.05, 0.2]}
