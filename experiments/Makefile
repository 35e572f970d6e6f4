# Ablations of the aha pipeline, as make rules on files: refinement on/off x controller (latent optimisation, the
# locomotion policy) x motion seeds x scenes (the furnished default room, generated furnished layouts, and a scene of
# your own). Every rule is one `aha` stage command, so `make -j N` runs independent stages in parallel and a re-run
# redoes only what changed. Results: $(OUT)/results.csv, $(OUT)/results.md and $(OUT)/contact_sheet.png (one
# rendered frame per run, refinement on).
#
#   make -C experiments -j 2                                  # default room + 3 layouts x 2 seeds x 2 controllers x refinement on/off
#   make -C experiments LAYOUTS="3100 3105" SEEDS="0 1 2"     # other settings
#   make -C experiments DEFAULT_ROOM= CONTROLLERS=policy      # leave the default room out; one controller
#   make -C experiments SCENE=/path/room.ply SCRIPT=/path/script.toml NAVMAP_FLAGS="--up -y --metres-per-unit 0.3"
#   make -C experiments -n                                    # what would run
#
# The layouts are `aha scene furnished --seed L` rooms and the default room is `aha scene room --seed
# $(DEFAULT_ROOM)` (the demo's room; its visit script, like theirs: door -> sofa, sit, stay, stand, reach onto the
# table); SCENE/SCRIPT add a run set named "user" for any scene and script. A run is ROOM-SEED-CONTROLLER.

AHA          ?= ../target/release/aha
PYTHON       ?= python3
OUT          ?= out
LAYOUTS      ?= 3100 3101 3102
SEEDS        ?= 0 1
# `aha motion --controller` values: what chooses the walks' start noises.
CONTROLLERS  ?= optimise policy
# The seed of the furnished default room (`aha scene room`); empty to leave it out.
DEFAULT_ROOM ?= 0
SIZE         ?= 96x54
# The frame of each run the contact sheet shows.
SHEET_FRAME  ?= 200
SHEET_END    := $(shell echo $$(($(SHEET_FRAME) + 1)))
# The contact sheet's camera: the demo's follow camera, looking down from 4 m (a room's walls hide a body seen from
# behind at head height).
FOLLOW       ?= --follow-side 35 --follow-height 4 --follow-distance 1.2
SCENE        ?=
SCRIPT       ?=
NAVMAP_FLAGS ?=

ROOMS := $(if $(DEFAULT_ROOM),default) $(LAYOUTS) $(if $(SCENE),user)
RUNS  := $(foreach r,$(ROOMS),$(foreach s,$(SEEDS),$(foreach c,$(CONTROLLERS),$(r)-$(s)-$(c))))

.PHONY: all clean
# Keep every intermediate file (make would delete the scene, the tracks, ...), but delete a target whose recipe
# failed (a redirected `aha eval` table, a copied frame: the aha commands themselves never leave half a file).
.SECONDARY:
.DELETE_ON_ERROR:
all: $(OUT)/results.csv

$(OUT)/avatar.bin:
	@mkdir -p $(@D)
	$(AHA) avatar --default --out $@

# A generated room, its truth and its visit script.
$(OUT)/room%/scene.ply:
	@mkdir -p $(@D)
	$(AHA) scene furnished --seed $* --out $@ --truth $(@D)/truth.json --script $(@D)/script.toml
$(OUT)/room%/script.toml: $(OUT)/room%/scene.ply ;

# The furnished default room (explicit rules win over the pattern above).
ifneq ($(DEFAULT_ROOM),)
$(OUT)/roomdefault/scene.ply:
	@mkdir -p $(@D)
	$(AHA) scene room --seed $(DEFAULT_ROOM) --out $@ --truth $(@D)/truth.json --script $(@D)/script.toml
$(OUT)/roomdefault/script.toml: $(OUT)/roomdefault/scene.ply ;
endif

# A scene of your own.
ifneq ($(SCENE),)
$(OUT)/roomuser/scene.ply: $(SCENE)
	@mkdir -p $(@D)
	cp $< $@
$(OUT)/roomuser/script.toml: $(SCRIPT)
	@mkdir -p $(@D)
	cp $< $@
endif

$(OUT)/room%/navmap.bin: $(OUT)/room%/scene.ply
	$(AHA) navmap --scene $< --out $@ --preview $(@D)/navmap.png $(if $(filter user,$*),$(NAVMAP_FLAGS))

# One run: room $(1), seed $(2), controller $(3); refinement on and off share the motion and the posed track.
define RUN
$(OUT)/$(1)-$(2)-$(3)/motion.npz: $(OUT)/room$(1)/navmap.bin $(OUT)/room$(1)/script.toml
	@mkdir -p $$(@D)
	$(AHA) motion --navmap $(OUT)/room$(1)/navmap.bin --script $(OUT)/room$(1)/script.toml --seed $(2) --controller $(3) --out $$@
$(OUT)/$(1)-$(2)-$(3)/posed_gaussians.bin: $(OUT)/avatar.bin $(OUT)/$(1)-$(2)-$(3)/motion.npz
	$(AHA) pose --avatar $(OUT)/avatar.bin --motion $(OUT)/$(1)-$(2)-$(3)/motion.npz --navmap $(OUT)/room$(1)/navmap.bin --out $$@
$(OUT)/$(1)-$(2)-$(3)/refined-%.bin: $(OUT)/$(1)-$(2)-$(3)/posed_gaussians.bin
	$(AHA) refine --track $$< --motion $(OUT)/$(1)-$(2)-$(3)/motion.npz --avatar $(OUT)/avatar.bin --scene $(OUT)/room$(1)/scene.ply \
		--navmap $(OUT)/room$(1)/navmap.bin --out $$@ $$(if $$(filter off,$$*),--off)
$(OUT)/$(1)-$(2)-$(3)/metrics-%.json: $(OUT)/$(1)-$(2)-$(3)/refined-%.bin
	$(AHA) eval --motion $(OUT)/$(1)-$(2)-$(3)/motion.npz --navmap $(OUT)/room$(1)/navmap.bin --track $$< \
		--scene $(OUT)/room$(1)/scene.ply --avatar $(OUT)/avatar.bin --out $$@ > $$(@:.json=.txt)
$(OUT)/$(1)-$(2)-$(3)/frame.png: $(OUT)/$(1)-$(2)-$(3)/refined-on.bin
	$(AHA) render --scene $(OUT)/room$(1)/scene.ply --track $$< --camera follow $(FOLLOW) --up z --size $(SIZE) \
		--frames $(SHEET_FRAME)..$(SHEET_END) --out $(OUT)/$(1)-$(2)-$(3)/render --background 0.85,0.9,0.97
	cp $$$$(ls $(OUT)/$(1)-$(2)-$(3)/render/frames/*.png | head -n 1) $$@
endef
$(foreach r,$(ROOMS),$(foreach s,$(SEEDS),$(foreach c,$(CONTROLLERS),$(eval $(call RUN,$(r),$(s),$(c))))))

METRICS := $(foreach r,$(RUNS),$(OUT)/$(r)/metrics-on.json $(OUT)/$(r)/metrics-off.json)
FRAMES  := $(foreach r,$(RUNS),$(OUT)/$(r)/frame.png)

$(OUT)/results.csv: $(METRICS) $(FRAMES) collect.py
	$(PYTHON) collect.py --out $(OUT) $(RUNS)

clean:
	rm -rf $(OUT)
