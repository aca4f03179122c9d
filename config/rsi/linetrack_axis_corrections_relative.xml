<!-- RSI ethernet configuration for linetrack with RSI_ON(#RELATIVE): axis correction increments,
     one datagram each way per interpolation cycle. As linetrack_axis_corrections.xml, but
     HOLDON="0" on AK: a late reply then makes a zero increment (the arm holds), where
     HOLDON="1" would repeat the last increment and keep the arm moving. linetrack computes each
     increment against the controller's setpoint ASPos, so a lost one is made good by the next.
     Use with robot.rsi.mode: relative and config/rsi/linetrack_rsi_relative.src. -->
<ROOT>
  <CONFIG>
    <IP_NUMBER>192.168.1.50</IP_NUMBER>
    <PORT>49152</PORT>
    <SENTYPE>LineTrack</SENTYPE>
    <ONLYSEND>FALSE</ONLYSEND>
  </CONFIG>
  <SEND>
    <ELEMENTS>
      <ELEMENT TAG="DEF_RIst" TYPE="DOUBLE" INDX="INTERNAL" />
      <ELEMENT TAG="DEF_AIPos" TYPE="DOUBLE" INDX="INTERNAL" />
      <ELEMENT TAG="DEF_ASPos" TYPE="DOUBLE" INDX="INTERNAL" />
      <ELEMENT TAG="DEF_Delay" TYPE="LONG" INDX="INTERNAL" />
    </ELEMENTS>
  </SEND>
  <RECEIVE>
    <ELEMENTS>
      <ELEMENT TAG="AK.A1" TYPE="DOUBLE" INDX="1" HOLDON="0" />
      <ELEMENT TAG="AK.A2" TYPE="DOUBLE" INDX="2" HOLDON="0" />
      <ELEMENT TAG="AK.A3" TYPE="DOUBLE" INDX="3" HOLDON="0" />
      <ELEMENT TAG="AK.A4" TYPE="DOUBLE" INDX="4" HOLDON="0" />
      <ELEMENT TAG="AK.A5" TYPE="DOUBLE" INDX="5" HOLDON="0" />
      <ELEMENT TAG="AK.A6" TYPE="DOUBLE" INDX="6" HOLDON="0" />
      <ELEMENT TAG="Stop" TYPE="BOOL" INDX="7" HOLDON="0" />
    </ELEMENTS>
  </RECEIVE>
</ROOT>
