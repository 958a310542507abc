# The 30 RobMRAG categories, in the order of the released evaluation script
# (XieZilongAI/RobMRAG test/cal_test_mani_succ_rate.py, conf.category_types): 20 seen, then 10 unseen.
# This file is the single source of the category list and of the split; see PROTOCOL.md 1.1-1.3.
#
# Per category:
#   split:    seen (80/20 train/test instances) or unseen (every instance is test)
#   names:    nouns a person uses for the object (instructions and retrieval text; first = canonical)
#   parts:    the movable-part semantics its procedural generator makes (see robmrag/assets/generators)
pooling:
  # The released aggregation pools Printer into "seen" (its train_cat list holds it). Reports give both.
  released_seen_extra: [Printer]
categories:
  - {name: Safe,             split: seen,   names: [safe, strongbox, lockbox],               parts: [door]}
  - {name: Door,             split: seen,   names: [door, room door, hinged door],          parts: [door]}
  - {name: Display,          split: seen,   names: [display, monitor, screen],               parts: [screen]}
  - {name: Refrigerator,     split: seen,   names: [refrigerator, fridge],                   parts: [door]}
  - {name: Laptop,           split: seen,   names: [laptop, notebook computer],              parts: [lid]}
  - {name: Lighter,          split: seen,   names: [lighter, flip lighter],                  parts: [lid]}
  - {name: Microwave,        split: seen,   names: [microwave, microwave oven],              parts: [door]}
  - {name: Mouse,            split: seen,   names: [computer mouse, mouse],                  parts: [button, wheel]}
  - {name: Box,              split: seen,   names: [box, storage box, chest],                parts: [lid]}
  - {name: TrashCan,         split: seen,   names: [trash can, bin, waste bin],              parts: [lid, door]}
  - {name: KitchenPot,       split: seen,   names: [kitchen pot, cooking pot, saucepan],     parts: [lid]}
  - {name: Suitcase,         split: seen,   names: [suitcase, luggage],                      parts: [lid, handle]}
  - {name: Pliers,           split: seen,   names: [pliers],                                 parts: [leg]}
  - {name: StorageFurniture, split: seen,   names: [cabinet, storage cabinet, dresser, wardrobe], parts: [drawer, door]}
  - {name: Remote,           split: seen,   names: [remote control, remote],                 parts: [button]}
  - {name: Bottle,           split: seen,   names: [bottle],                                 parts: [cap]}
  - {name: FoldingChair,     split: seen,   names: [folding chair, chair],                   parts: [seat]}
  - {name: Toaster,          split: seen,   names: [toaster],                                parts: [slider, knob]}
  - {name: Lamp,             split: seen,   names: [desk lamp, lamp],                        parts: [arm, head]}
  - {name: Dispenser,        split: seen,   names: [dispenser, soap dispenser, pump bottle], parts: [pump, lid]}
  - {name: Toilet,           split: unseen, names: [toilet],                                 parts: [lid, seat]}
  - {name: Scissors,         split: unseen, names: [scissors],                               parts: [blade]}
  - {name: Table,            split: unseen, names: [table, desk],                            parts: [drawer, door]}
  - {name: Printer,          split: unseen, names: [printer],                                parts: [lid, tray]}
  - {name: Kettle,           split: unseen, names: [kettle, electric kettle],                parts: [lid]}
  - {name: USB,              split: unseen, names: [USB stick, USB drive, flash drive],      parts: [cap]}
  - {name: WashingMachine,   split: unseen, names: [washing machine, washer],                parts: [door]}
  - {name: Oven,             split: unseen, names: [oven],                                   parts: [door]}
  - {name: Faucet,           split: unseen, names: [faucet, tap],                            parts: [lever, spout]}
  - {name: Phone,            split: unseen, names: [phone, flip phone],                      parts: [lid, button]}
